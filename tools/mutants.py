"""Deliberate breakages of lfid, each run against the quick-suite tests that
cover it: a test suite that lets one pass is missing a check.

    make mutants              # every mutant
    make mutants ONLY=resume  # the mutants whose name contains "resume"

Each mutant is applied to a scratch copy of this checkout (the files git
tracks or would track), never to the checkout itself, and its covering tests
run there (``PYTHONPATH`` puts the copy's ``src`` before the editable
install). A mutant whose code no longer matches is reported as stale, so the
list cannot silently stop breaking anything. Opt-in: not part of CI.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutant:
    """A named breakage: ``edits`` (file, text, replacement), each text found
    once, and the quick-suite tests (pytest node ids) that must catch it."""

    name: str
    edits: tuple
    tests: tuple


MUTANTS = (
    Mutant("resume off", (("src/lfid/train.py", "    if last.exists():\n        state = load_checkpoint(",
                           "    if False:\n        state = load_checkpoint("),),
           ("tests/test_train.py::test_an_interrupted_run_resumes_to_the_same_weights",)),
    Mutant("progress file ignored",
           (("src/lfid/evaluate.py", "    done = _read_progress(progress_path, fingerprint)",
             "    done = {}"),),
           ("tests/test_evaluate.py::test_an_interrupted_evaluation_resumes",)),
    Mutant("invalid candidates cost an attempt",
           (("src/lfid/evaluate.py", "        if status != 0:\n            self.attempts += 1",
             "        if True:\n            self.attempts += 1"),),
           ("tests/test_evaluate.py::test_invalid_candidates_cost_no_attempt_as_phyre_counts",)),
    Mutant("RAND order reversed",
           (("src/lfid/evaluate.py", "        return -np.asarray(candidate_indices, dtype=np.float64)",
             "        return np.asarray(candidate_indices, dtype=np.float64)"),),
           ("tests/test_evaluate.py::test_random_is_phyres_random_agent",)),
    Mutant("DDP agreement off",
           (("src/lfid/train.py", "    if dist_info.world_size == 1:\n        return tuple(bool(f) for f in flags)",
             "    if True:\n        return tuple(bool(f) for f in flags)"),),
           ("tests/test_train.py::test_ddp_ranks_stop_together_when_one_is_interrupted",)),
    Mutant("codec without its reference",
           (("src/lfid/data/codec.py", "    deltas[0] = frames[0] - reference", "    deltas[0] = frames[0]"),
            ("src/lfid/data/codec.py", "    np.add(deltas[0], reference, out=out[0])",
             "    np.copyto(out[0], deltas[0])")),
           ("tests/test_datasets.py::test_the_store_is_compact_and_reads_back_exactly",)),
    Mutant("stale temporary folders kept",
           (("src/lfid/data/build.py", "    for stale in store.glob(f\"{folder.name}.tmp-*\"):\n"
             "        shutil.rmtree(stale, ignore_errors=True)",
             "    for stale in store.glob(f\"{folder.name}.tmp-*\"):\n        pass"),),
           ("tests/test_kills_and_cli.py::test_a_killed_data_build_resumes_to_identical_bytes",)),
    Mutant("export overwrites OUT",
           (("src/lfid/export.py", "    if not out.exists() and not out.is_symlink():\n        return False",
             "    return out.exists()"),),
           ("tests/test_export.py::test_export_never_destroys_what_it_did_not_write",)),
    Mutant("a hostile config key accepted",
           (("src/lfid/models/registry.py", "    check_config(name, config, schema, where, schema_of)\n    try:",
             "    try:"),
            ("src/lfid/models/registry.py", "    if schema is not None:\n        check_config(name, config, schema, \"model config\", schema_of)",
             "    pass")),
           ("tests/test_export.py::test_a_tampered_or_mismatched_export_is_refused_in_one_sentence",)),
    Mutant("the interval's seed term dropped",
           (("src/lfid/statistics.py", "        if seeds > 1:\n            terms.append((seed_variance(side) / seeds, seeds - 1))",
             "        if False:\n            terms.append((seed_variance(side) / seeds, seeds - 1))"),),
           ("tests/test_statistics.py::test_the_interval_holds_its_95_percent_under_the_null",)),
    Mutant("online attempts not replayed on resume",
           (("src/lfid/online.py", "                scorer.observe(pool, task_id, attempted, candidates[attempted], statuses)\n"
             "                bar.update()\n                continue",
             "                bar.update()\n                continue"),),
           ("tests/test_online.py::test_an_interrupted_online_evaluation_replays_its_attempts_and_ends_the_same",)),
    Mutant("an online scorer sees the simulations run ahead",
           (("src/lfid/online.py", "    return record, indices, known[indices].astype(np.int8), simulations",
             "    indices = np.flatnonzero(known != UNKNOWN_STATUS)\n"
             "    return record, indices, known[indices].astype(np.int8), simulations"),),
           ("tests/test_online.py::test_an_online_scorer_sees_each_task_after_it_and_only_its_own_attempts",)),
    Mutant("online walk stops at the first success",
           (("src/lfid/online.py", "    while valid < MAX_ATTEMPTS and position < len(order):",
             "    while valid < MAX_ATTEMPTS and position < len(order) and solved_at is None:"),),
           ("tests/test_online.py::test_the_walk_goes_on_past_a_success_to_100_valid_attempts",)),
    Mutant("MEM-O weighs a success once",
           (("src/lfid/evaluate.py", "np.add.at(self.solved[key], valid, weight * (statuses[statuses != 0] > 0))",
             "np.add.at(self.solved[key], valid, 1.0 * (statuses[statuses != 0] > 0))"),),
           ("tests/test_online.py::test_mem_o_updates_as_phyres_memoize_agent",)),
    Mutant("DQN-O never steps",
           (("src/lfid/scoring.py", "                optimizer.step()", "                pass"),),
           ("tests/test_dqn.py::test_dqn_o_fine_tunes_after_each_task_and_resumes_to_the_same_weights",)),
    Mutant("PHYRE's draws not half solved",
           (("src/lfid/data/dataset.py", "                np.concatenate([rng.choice(self.positives, size=half),",
             "                np.concatenate([rng.choice(np.r_[self.positives, self.negatives], size=half),"),),
           ("tests/test_datasets.py::test_phyres_draws_make_every_batch_exactly_half_solved",)),
    Mutant("a lazy import of a higher layer",
           (("src/lfid/data/build.py", "        from lfid.sim.protocol import UNKNOWN_STATUS as UNKNOWN",
             "        from lfid.evaluate import UNKNOWN"),),
           ("tests/test_import_graph.py::test_every_module_has_a_layer_and_imports_none_above_it",)),
    Mutant("PHYRE's stem keeps timm's conv1",
           (("src/lfid/models/dqn.py", "            trunk.conv1.reset_parameters()", "            pass"),),
           ("tests/test_dqn.py::test_the_paper_dqn_has_phyres_stem_and_the_cpu_dqn_keeps_its_own",)),
    Mutant("the Slurm executor trains here",
           (("src/lfid/experiment/executors.py", "        missing = [s for s in plan.stages.values() if s.remote and not s.done(store)]",
             "        missing = []"),),
           ("tests/test_executors.py::test_an_experiment_through_submitit_gives_the_local_record",)),
    Mutant("a training stage ignores its scale's resources",
           (("src/lfid/experiment/plan.py", "resources=scale.train_resources))",
             "resources=replace(scale.train_resources, gpus=0)))"),),
           ("tests/test_executors.py::test_a_training_stage_asks_what_its_scale_gives",)),
    Mutant("lfid evaluate names its folder its own way",
           (("src/lfid/cli/commands.py", "        out = args.out or eval_folder(store_of(cache_dir.parent), scorer, config)",
             "        out = args.out or store_of(cache_dir.parent) / \"eval\" / scorer.name"),),
           ("tests/test_executors.py::test_a_command_line_evaluation_is_the_experiments_own",)),
    Mutant("channels_last asked for, not trained with",
           (("src/lfid/train.py", "    if config.channels_last:  # 4-d weights only",
             "    if False:  # 4-d weights only"),),
           ("tests/test_train.py::test_channels_last_trains_and_scores_the_same_model_to_float_rounding",)),
    Mutant("channels_last asked for, not scored with",
           (("src/lfid/scoring.py", "        if self.channels_last:\n            self.model = self.model.to(",
             "        if False:\n            self.model = self.model.to("),),
           ("tests/test_train.py::test_channels_last_trains_and_scores_the_same_model_to_float_rounding",)),
    Mutant("the options file is ignored",
           (("src/lfid/cli/commands.py", "    options = load_options(args.options) if args.options else ExperimentOptions()",
             "    options = ExperimentOptions()"),),
           ("tests/test_options.py::test_lfid_experiment_reads_its_options_from_a_file_and_flags_over_it",)),
    Mutant("a flag does not go over the options file",
           (("src/lfid/cli/commands.py", "        setups=_csv(args.setups), folds=folds,",
             "        setups=_csv(args.setups), folds=None,"),),
           ("tests/test_options.py::test_lfid_experiment_reads_its_options_from_a_file_and_flags_over_it",)),
    Mutant("the dry run lists a done stage",
           (("src/lfid/experiment/executors.py", "                if stage.name in listed or stage.done(self.store):",
             "                if stage.name in listed:"),),
           ("tests/test_executors.py::test_the_executors_run_a_stage_kind_they_do_not_know",)),
    Mutant("the scoring memory remembers nothing",
           (("src/lfid/sim/remembering.py", "        if key in self._kept:\n            self._kept.move_to_end(key)",
             "        if False:\n            self._kept.move_to_end(key)"),),
           ("tests/test_remembering.py",)),
    Mutant("the scoring memory ignores the rollout length",
           (("src/lfid/sim/remembering.py", "stride=stride, max_frames=max_frames,\n                        resolution",
             "stride=stride,\n                        resolution"),),
           ("tests/test_remembering.py::test_a_repeated_call_is_answered_from_memory_with_the_pools_result",)),
    Mutant("the scoring memory never forgets",
           (("src/lfid/sim/remembering.py", "        while self._bytes > self.max_bytes:",
             "        while False:"),),
           ("tests/test_remembering.py::test_beyond_its_budget_it_forgets_the_least_recently_used",)),
    Mutant("evaluations bypass the scoring memory",
           (("src/lfid/experiment/stages.py", "        pool = ws.scoring_pool or ws.pool",
             "        pool = ws.pool"),),
           ("tests/test_experiment.py::test_a_cell_with_seeds_runs_once_per_seed_and_reports_the_spread",)),
    Mutant("stage times are not kept",
           (("src/lfid/experiment/executors.py", "                    self._timed(stage, time.perf_counter() - started)",
             "                    pass"),),
           ("tests/test_experiment.py::test_tiny_experiment_end_to_end_rerun_and_report",)),
    Mutant("lfid train names its run its own way",
           (("src/lfid/cli/commands.py", "    out = args.out or _store_run(config)",
             "    out = args.out or default_cache_dir().parent / \"store\" / \"runs\" / config.model"),),
           ("tests/test_executors.py::test_command_line_data_and_training_are_the_experiments_own",)),
    Mutant("lfid data build names its dataset its own way",
           (("src/lfid/cli/commands.py", "        out = args.out or data_folder(store, config)",
             "        out = args.out or store / \"data\" / config.split"),),
           ("tests/test_executors.py::test_command_line_data_and_training_are_the_experiments_own",)),
    Mutant("a record keeps the rows of cells its file dropped",
           (("src/lfid/experiment/records.py", "        if dropped:\n            log(",
             "        if False:\n            log("),),
           ("tests/test_experiment.py::test_a_record_drops_the_rows_of_cells_its_edited_file_no_longer_has",)),
    Mutant("a --config file is ignored",
           (("src/lfid/cli/parsing.py", "    rest = _from_config_file(command, rest)",
             "    rest = [t for t in rest if t != \"--config\" and not t.endswith(\".yaml\")]"),),
           ("tests/test_docs_and_cli.py::test_a_yaml_file_of_options_works_where_flags_do",)),
    Mutant("a --config file goes over the flags",
           (("src/lfid/cli/parsing.py", "    return given + out", "    return out + given"),),
           ("tests/test_docs_and_cli.py::test_a_yaml_file_of_options_works_where_flags_do",)),
    Mutant("old spellings are refused",
           (("src/lfid/cli/parsing.py", "    rest = _old_spellings(command, rest)", "    pass"),),
           ("tests/test_docs_and_cli.py::test_old_spellings_work_for_a_release_with_a_notice",)),
    Mutant("counts are not checked",
           (("src/lfid/cli/parsing.py", "    options.check()\n", "    pass\n"),),
           ("tests/test_docs_and_cli.py::test_a_bad_command_line_is_answered_in_one_line",)),
    Mutant("a bad flag gets tyro's framed message",
           (("src/lfid/cli/parsing.py", "raise ParseError(_one_line(captured.getvalue(), prog))",
             "raise ParseError(captured.getvalue())"),),
           ("tests/test_docs_and_cli.py::test_a_bad_command_line_is_answered_in_one_line",)),
    Mutant("a bare --ray has no value",
           (("src/lfid/cli/parsing.py", "    rest = _bare_values(rest)", "    pass"),),
           ("tests/test_docs_and_cli.py::test_flags_that_may_stand_alone",)),
    Mutant("the deep stem is the wide one",
           (("src/lfid/models/resnet_trunk.py", '    if stem == "deep":', "    if False:"),),
           ("tests/test_video_cnn.py::test_the_deep_stem_is_timms_and_survives_a_checkpoint",)),
    Mutant("the deep stem is not recorded",
           (("src/lfid/models/resnet_trunk.py", '    if stem != "wide":\n        model.resolved_config["stem"] = stem',
             '    if False:\n        model.resolved_config["stem"] = stem'),),
           ("tests/test_video_cnn.py::test_the_deep_stem_is_timms_and_survives_a_checkpoint",)),
    Mutant("tyro's ASCII rules stay in the message",
           (("src/lfid/cli/parsing.py", '    lines = [line for line in lines if line.strip("-─━=")]',
             "    lines = [line for line in lines if line]"),),
           ("tests/test_docs_and_cli.py::test_a_bad_command_line_is_answered_in_one_line",)),
    Mutant("the process executor runs one job at a time",
           (("src/lfid/experiment/executors.py",
             "ProcessPoolExecutor(min(self.workers, len(jobs)), mp_context=context,",
             "ProcessPoolExecutor(1, mp_context=context,"),),
           ("tests/test_executors.py::test_the_process_executor_runs_jobs_side_by_side_longest_first",)),
    Mutant("the process executor starts the lightest first",
           (("src/lfid/experiment/executors.py", "key=lambda n: -waiting[n][0].weight",
             "key=lambda n: waiting[n][0].weight"),),
           ("tests/test_executors.py::test_the_process_executor_runs_jobs_side_by_side_longest_first",)),
    Mutant("the process executor does not wait for a job's needs",
           (("src/lfid/experiment/executors.py", "if all(a in results for a in after)]",
             "if True]"),),
           ("tests/test_executors.py::test_the_process_executor_runs_jobs_side_by_side_longest_first",)),
    Mutant("the process executor's workers outlive their driver",
           (("src/lfid/experiment/executors.py", "    signal_when_parent_dies(signal.SIGTERM)\n",
             "    pass\n"),),
           ("tests/test_executors.py::test_a_killed_drivers_workers_stop",)),
    Mutant("the plan leaves a cell's model options to its training job",
           (("src/lfid/experiment/plan.py",
             '    check_model_config(cell.model, config.model_config, f"cell {cell.id}\'s model config")',
             "    pass"),),
           ("tests/test_experiment.py::test_a_cells_bad_model_option_is_refused_before_anything_runs",)),
    Mutant("a file written for the cpu scale plans at the paper scale",
           (("src/lfid/experiment/plan.py", "    if experiment.scales and scale.name not in experiment.scales:",
             "    if False:"),),
           ("tests/test_experiment.py::test_the_small_miniature_shares_the_demos_runs_within_fold_0",)),
    Mutant("compare's setup filter keeps every setup",
           (("src/lfid/statistics.py", "        kept = [(r, f) for r, f in zip(results, files) if r[key] == wanted]",
             "        kept = list(zip(results, files))"),),
           ("tests/test_statistics.py::test_a_side_keeps_one_setup_of_a_record_that_ran_several",)),
    Mutant("AD ignores its image size",
           (("src/lfid/models/lfd.py", '    sizes = {} if image_size is None else {"image_size": image_size}',
             "    sizes = {}"),),
           ("tests/test_lfd.py::test_ad_at_another_size_takes_a_predictor_of_that_size",)),
    Mutant("the process executor keeps every core a job",
           (("src/lfid/experiment/executors.py",
             "return replace(job, resources=replace(job.resources, cpus=self.threads))",
             "return job"),),
           ("tests/test_executors.py::test_an_experiment_trained_side_by_side_gives_the_local_record",)),
    Mutant("invalid candidates are scored",
           (("src/lfid/evaluate.py",
             "    rows = np.arange(len(known)) if take is None else np.flatnonzero(known != 0)",
             "    rows = np.arange(len(known))"),),
           ("tests/test_evaluate.py::test_invalid_candidates_are_not_scored_and_change_no_attempt",
            "tests/test_evaluate.py::test_first_frame_scorer_gets_the_frames_of_its_pairs")),
    Mutant("unscored invalid candidates rank by their zero score",
           (("src/lfid/evaluate.py", "-np.where(invalid, 0.0, scores), invalid))",
             "-np.where(invalid, 0.0, scores)))"),),
           ("tests/test_evaluate.py::test_invalid_candidates_are_not_scored_and_change_no_attempt",
            "tests/test_evaluate.py::test_ranking_breaks_ties_by_index")),
    Mutant("heat maps score the invalid actions",
           (("src/lfid/report/heatmap.py", "        valid = np.flatnonzero(statuses != 0)",
             "        valid = np.arange(num_actions)"),),
           ("tests/test_heatmap.py", "tests/test_dqn.py")),
    Mutant("test samples planned without test_losses",
           (("src/lfid/experiment/plan.py", "                if experiment.test_losses:",
             "                if True:"),),
           ("tests/test_plan.py::test_without_test_losses_no_test_samples_nor_their_status_cache_are_planned",)),
    Mutant("--cells leaves serial AD without its predictor",
           (("src/lfid/experiment/plan.py", "            chosen.add(cell.predictor_from)",
             "            pass"),),
           ("tests/test_plan.py::test_cells_named_run_with_their_predictors_and_the_record_keeps_the_file",)),
    Mutant("--cells ignored",
           (("src/lfid/experiment/plan.py", "                if chosen is not None and cell.id not in chosen:",
             "                if False:"),),
           ("tests/test_plan.py::test_cells_named_run_with_their_predictors_and_the_record_keeps_the_file",)),
    Mutant("the family line always offers the models as named",
           (("src/lfid/report/experiments.py", "            return False\n    return True",
             "            return True\n    return True"),),
           ("tests/test_experiment.py::test_the_report_says_in_one_line_which_families_replaced_the_models",)),
    Mutant("the demo trains one at a time",
           (("src/lfid/demo.py", "        train_processes = min(2, usable_cores())",
             "        train_processes = 1"),),
           ("tests/test_demo.py::test_the_demo_trains_two_at_a_time_where_there_are_two_cores",)),
    Mutant("an experiment simulates what lfid ships",
           (("src/lfid/experiment/stages.py", "progress=ws.progress, log=ws.log, use_shipped=True)",
             "progress=ws.progress, log=ws.log, use_shipped=False)"),),
           ("tests/test_status_cache.py::test_an_experiments_status_cache_stage_takes_the_shipped_statuses",)),
    Mutant("shipped statuses unchecked",
           (("src/lfid/data/cache.py", "    verify_statuses(pool, taken, cache.actions(), statuses, checked, \"lfid's shipped statuses\",",
             "    0 and verify_statuses(pool, taken, cache.actions(), statuses, checked, \"lfid's shipped statuses\","),),
           ("tests/test_status_cache.py::test_shipped_statuses_that_disagree_with_the_simulator_are_refused",)),
    Mutant("the shipped file's hash unchecked",
           (("src/lfid/data/shipped.py", "    if sha256_file(path) != sha256:",
             "    if False:"),),
           ("tests/test_status_cache.py::test_a_shipped_file_is_read_only_where_it_is_the_pinned_one",)),
    Mutant("the two installs share a package",
           (("Makefile", "BASE := numpy 'tyro>=1.0,<2' tqdm filelock fsspec pillow",
             "BASE := numpy 'tyro>=1.0,<2' tqdm filelock fsspec"),),
           ("tests/test_docs_and_cli.py::test_the_two_installs_beside_each_other_share_only_the_base",)),
    Mutant("a free process lends nothing",
           (("src/lfid/experiment/executors.py", "                       and idle())",
             "                       and False)"),),
           ("tests/test_executors.py::test_a_free_process_lends_its_cores_to_ready_stages_once_every_job_started",)),
    Mutant("ready stages while a job waits",
           (("src/lfid/experiment/executors.py", "                ran = (idle is not None and not waiting and",
             "                ran = (idle is not None and"),),
           ("tests/test_executors.py::test_a_free_process_lends_its_cores_to_ready_stages_once_every_job_started",)),
    Mutant("a ready stage may be a training",
           (("src/lfid/experiment/executors.py", "                if stage.remote:  # its job",
             "                if False:  # its job"),),
           ("tests/test_executors.py::test_the_ready_stages_stop_at_a_cell_still_training",)),
    Mutant("the base install lacks what lfid setup imports",
           (("Makefile", "'tyro>=1.0,<2' tqdm filelock", "'tyro>=1.0,<2' filelock"),),
           ("tests/test_docs_and_cli.py::test_lfid_setup_imports_only_the_packages_make_installs_before_torch",)),
)


def scratch_copy(into: Path) -> None:
    """The files git tracks or would track (the working tree's versions)."""
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-co", "--exclude-standard", "-z"],
                            capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, listed):
        source = ROOT / name
        if source.is_file():
            target = into / name
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)


def apply(mutant: Mutant, copy: Path) -> bool:
    """Apply the edits in ``copy``; False where a text is not found once (stale)."""
    for name, text, replacement in mutant.edits:
        path = copy / name
        source = path.read_text()
        if source.count(text) != 1:
            return False
        path.write_text(source.replace(text, replacement))
    return True


def run(mutant: Mutant) -> tuple:
    """(verdict, seconds): caught, survived or stale."""
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="lfid-mutant-") as scratch:
        copy = Path(scratch)
        scratch_copy(copy)
        if not apply(mutant, copy):
            return "stale (its code changed: update the mutant)", time.monotonic() - started
        code = _pytest(copy, mutant.tests)
    verdict = "caught" if code == 1 else (
        "survived" if code == 0 else f"error (pytest exit {code})")
    return verdict, time.monotonic() - started


def _pytest(copy: Path, tests) -> int:
    env = dict(os.environ, PYTHONPATH=str(copy / "src"))
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                           *tests], cwd=copy, env=env, capture_output=True, text=True).returncode


def control(chosen) -> bool:
    """The covering tests pass on an unbroken scratch copy (else a 'caught'
    would mean nothing)."""
    with tempfile.TemporaryDirectory(prefix="lfid-mutant-") as scratch:
        scratch_copy(Path(scratch))
        return _pytest(Path(scratch), sorted({t for m in chosen for t in m.tests})) == 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="run the mutants whose name contains this")
    args = parser.parse_args()
    chosen = [m for m in MUTANTS if args.only in m.name]
    if not control(chosen):
        print("the covering tests fail on the unbroken copy; fix them first")
        return 2
    results = []
    for mutant in chosen:
        verdict, seconds = run(mutant)
        results.append(verdict)
        print(f"{mutant.name:40s} {verdict} ({seconds:.0f} s)", flush=True)
    caught = sum(v == "caught" for v in results)
    print(f"{caught} of {len(results)} mutants caught")
    return 0 if caught == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
