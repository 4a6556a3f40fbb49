"""How an experiment runs, as one options object: validated on creation,
read from a YAML file that is data (checked before anything runs), and a
flag given on the command line over the file's value."""

from __future__ import annotations

import pytest

import lfid.cli
from lfid.errors import LfidError
from lfid.experiment import ExperimentOptions, SlurmSettings, load_options


def test_options_are_checked_when_made():
    options = ExperimentOptions(setups=("within", "2b-cross"), folds=[0, 1])
    assert options.setups == ("ball_within_template", "two_balls_cross_template")
    assert options.folds == (0, 1)
    for bad, message in ((dict(setups=("sideways",)), "setups are some of"),
                         (dict(folds=(10,)), "fold 10 is not 0..9"),
                         (dict(holdout="train"), "holdout is one of"),
                         (dict(gpus_per_cell=-1), "gpus_per_cell is a non-negative"),
                         (dict(ray=True, slurm=SlurmSettings()), "one of Ray and Slurm"),
                         (dict(slurm="gpu"), "slurm is a mapping"),
                         (dict(pretrained={"vit": 3}), "pretrained maps a model family")):
        with pytest.raises(LfidError, match=message):
            ExperimentOptions(**bad)


def test_an_options_file_is_data(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text("setups: [cross]\nfolds: [2]\ndry_run: true\n"
                    "slurm: {partition: gpu, extra: {slurm_qos: high}}\n")
    options = load_options(good)
    assert options.setups == ("ball_cross_template",) and options.folds == (2,)
    assert options.dry_run and options.slurm == SlurmSettings(partition="gpu",
                                                             extra={"slurm_qos": "high"})
    assert options.overridden(folds=(0,), dry_run=None).folds == (0,)
    cases = {"setups: [cross]\nfold: [2]\n": "'fold' is not a ExperimentOptions field",
             "dry_run: yes please\n": "dry_run must be true or false",
             "folds: 0\n": "folds must be a list",
             "slurm: {partition: gpu, command: rm}\n": "'command' is not a SlurmSettings field",
             "slurm: {extra: {mail: x}}\n": "submitit's slurm_\\* ones",
             "- a\n- b\n": "must hold a mapping",
             "setups: [cross\n": "is not valid YAML"}
    for number, (text, message) in enumerate(cases.items()):
        bad = tmp_path / f"bad{number}.yaml"
        bad.write_text(text)
        with pytest.raises(LfidError, match=message):
            load_options(bad)
    huge = tmp_path / "huge.yaml"
    huge.write_text("# " + "x" * 70_000)
    with pytest.raises(LfidError, match="larger than an options file"):
        load_options(huge)


def test_lfid_experiment_reads_its_options_from_a_file_and_flags_over_it(
        tmp_path, monkeypatch, capsys, pool):
    """A file that asks for fold 1 on cross; --folds 0 on the command line
    goes over its folds (a dry run, asked for on both, so that nothing runs
    even where the file is ignored). Nothing is written."""
    monkeypatch.setenv("LFID_HOME", str(tmp_path / "home"))
    options = tmp_path / "options.yaml"
    options.write_text("setups: [cross]\nfolds: [1]\ndry_run: true\nprogress: false\n")
    assert lfid.cli.main(["experiment", "demo", "--options", str(options), "--folds", "0",
                          "--dry-run", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "demo random: cross fold 0" in out and "fold 1" not in out and "would" in out
    assert not (tmp_path / "home" / "experiments").exists()
    options.write_text("setups: [cross]\nfolds: [1]\nworkers: 2\n")
    assert lfid.cli.main(["experiment", "demo", "--options", str(options)]) == 2
    err = capsys.readouterr().err
    assert "'workers' is not a ExperimentOptions field" in err and err.count("\n") == 1
