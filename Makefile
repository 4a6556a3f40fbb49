# Two environments: .venv (Python 3.11, the ML stack) and .venv-sim (Python 3.9,
# phyre 0.2.2). Every target creates what it needs, idempotently.
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
# torch and torchvision from the local wheel store where there is one (pip's
# configured find-links/index); never let an install pick a multi-GB build by itself.
TORCH := torch==2.14.1 torchvision==0.29.1
# pip byte-compiles what it installs. Leaving that to the first import
# (--no-compile) saved about 13 s of set-up, but where PYTHONDONTWRITEBYTECODE
# is set (as on the development machine) nothing is ever cached, and every
# process that imports torch then spends ~11 s more CPU compiling it.
PIP := $(BIN)/pip install --quiet --disable-pip-version-check
export LFID_HOME ?= $(CURDIR)/.lfid
export LFID_SIM_VENV ?= $(CURDIR)/.venv-sim
PYTEST_ARGS ?=
# `make test` runs the suite on two pytest-xdist workers, one test file each at
# a time (tests of one file share their fixtures); PYTEST_WORKERS=0 runs it in
# one process.
PYTEST_WORKERS ?= 2

.PHONY: setup demo test test-slow bench mutants clean
# pip installs on one core, so the two environments install side by side:
# `lfid setup` makes the simulator's venv from the source tree with the base's
# packages (tyro's bounds as pyproject.toml's), not torch; then the rest of
# lfid's dependencies install beside torch.
setup:
	$(MAKE) -j2 $(VENV)/.installed $(LFID_SIM_VENV)/lfid-sim.json

# What `lfid setup` imports, and the two packages both installs below need
# (torch's and the rest's closures share fsspec and pillow): each package is
# installed by one pip, never by two at once (tests/test_docs_and_cli.py).
BASE := numpy 'tyro>=1.0,<2' tqdm filelock fsspec pillow
$(VENV)/.installed-base: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PIP) $(BASE)
	touch $@

$(VENV)/.installed-torch: $(VENV)/.installed-base
	$(PIP) $(TORCH)
	touch $@

# lfid's dependencies but torch and timm (which needs it), read from
# pyproject.toml, installed beside torch once the simulator's venv is made.
$(VENV)/.installed-rest: $(VENV)/.installed-base $(LFID_SIM_VENV)/lfid-sim.json
	$(PIP) $$($(BIN)/python -c 'import tomllib; print(" ".join(d for d in tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"] if d.split(">")[0] not in ("torch", "timm")))')
	touch $@

# lfid and what it needs to run; the demo needs no more.
$(VENV)/.installed-core: $(VENV)/.installed-torch $(VENV)/.installed-rest
	$(PIP) -e .
	touch $@

# With the tests' tools and the cluster extras (Ray, submitit).
$(VENV)/.installed: $(VENV)/.installed-core
	$(PIP) -e '.[dev,ray,slurm]'
	touch $@

$(LFID_SIM_VENV)/lfid-sim.json: $(VENV)/.installed-base
	PYTHONPATH=src $(BIN)/python -c 'import sys; from lfid.cli import main; sys.exit(main(["setup"]))'

demo:
	$(MAKE) -j2 $(VENV)/.installed-core $(LFID_SIM_VENV)/lfid-sim.json
	$(BIN)/lfid demo

test: setup
	$(BIN)/python -m pytest -m "not slow" -n $(PYTEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

test-slow: setup
	$(BIN)/python -m pytest $(PYTEST_ARGS)

bench: setup
	$(BIN)/python benchmarks/bench_simulator.py

# Deliberate breakages, each against the quick-suite tests that cover it
# (tools/mutants.py); opt-in, not part of CI. ONLY=resume runs a subset.
ONLY ?=
mutants: setup
	$(BIN)/python tools/mutants.py --only "$(ONLY)"

clean:
	rm -rf $(VENV) $(LFID_SIM_VENV) $(LFID_HOME)
