"""Experiments: the paper's, one YAML file each, as a plan of stages run by
an executor.

- ``spec``: scales, cells and experiment files (validated, seeds and exp5's
  ladder expanded);
- ``plan``: an experiment at a scale, setups and folds -> a graph of
  hash-named stages (a pure function);
- ``stages``: a class per kind of stage: what it does, when it is done, what
  it costs and asks for;
- ``resources``: a stage's resources, and its work as a job to send elsewhere;
- ``costs``: what stages cost, for the dry run;
- ``executors``: local, dry run, Ray and Slurm (submitit), and ``run_experiment``;
- ``options``: how an experiment runs (``ExperimentOptions``), from flags or a YAML file;
- ``records``: the typed cell records that ``lfid report`` reads.
"""

from lfid.experiment.executors import (DryRunExecutor, Executor, LocalExecutor, RayExecutor,
                                       SubmititExecutor, run_experiment)
from lfid.experiment.options import ExperimentOptions, SlurmSettings, load_options
from lfid.experiment.plan import Plan, Stage, plan_experiment, train_config
from lfid.experiment.records import RECORD, STAGE_TIMES, CellRecord, experiment_folder
from lfid.experiment.spec import (HOLDOUTS, SCALES, SHORT, TRAIN_SPLIT, Cell, Experiment, Scale,
                                  experiment_from_dict, experiments_folder, fold_tasks,
                                  folds_to_run, load_experiment, spread_over_templates)

__all__ = ["CellRecord", "Cell", "DryRunExecutor", "Executor", "Experiment", "ExperimentOptions",
           "HOLDOUTS", "LocalExecutor", "Plan", "RECORD", "RayExecutor", "SCALES", "SHORT",
           "STAGE_TIMES", "Scale", "SlurmSettings", "Stage", "SubmititExecutor", "TRAIN_SPLIT",
           "experiment_folder", "experiment_from_dict", "experiments_folder", "fold_tasks",
           "folds_to_run", "load_experiment", "load_options", "plan_experiment",
           "run_experiment", "spread_over_templates", "train_config"]
