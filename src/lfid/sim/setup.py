"""``lfid setup``: make the simulator venv and prove it with one simulation.

``setup_sim_env`` finds a 3.9 interpreter, makes the venv, installs phyre,
verifies it by simulating one action through a real worker and records the
versions in ``<venv>/lfid-sim.json``. It is idempotent: a venv whose record
matches the wanted requirements is left alone. It sits above both the venv's
facts (``lfid.sim.environment``) and the pool that runs in the venv.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable

from lfid.files import write_json_atomic
from lfid.sim.environment import (RECORD_NAME, SIM_REQUIREMENTS, find_python39, load_record,
                                  run_step, venv_python)
from lfid.sim.pool import SimulatorPool


def setup_sim_env(venv: Path, force: bool = False,
                  log: Callable[[str], None] = print) -> dict:
    """Create (or verify) the simulator venv and return its record.

    Args:
        venv: where the venv lives.
        force: rebuild even where a matching record exists.
        log: where progress lines go.
    """
    venv = Path(venv).absolute()
    record = load_record(venv)
    if (not force and record is not None and venv_python(venv).exists()
            and record.get("requirements") == list(SIM_REQUIREMENTS)):
        log(f"simulator environment ok: {venv} (phyre {record['phyre']}, "
            f"Python {record['python']})")
        return record

    python39 = find_python39()
    log(f"creating the simulator environment at {venv} with {python39}")
    (venv / RECORD_NAME).unlink(missing_ok=True)
    run_step([python39, "-m", "venv", "--clear", str(venv)], "create the venv")
    run_step([str(venv_python(venv)), "-m", "pip", "install", "--quiet",
              "--disable-pip-version-check", *SIM_REQUIREMENTS], "install phyre")

    started = time.perf_counter()
    with SimulatorPool(num_workers=1, venv=venv, require_record=False) as pool:
        versions = pool.versions()
        status = pool.verify_one_action()
    record = {
        "python": versions["python"],
        "phyre": versions["phyre"],
        "numpy": versions["numpy"],
        "requirements": list(SIM_REQUIREMENTS),
        "interpreter": python39,
        "verified_status": status,
        "verify_seconds": round(time.perf_counter() - started, 2),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "main_python": "%d.%d.%d" % sys.version_info[:3],
    }
    write_json_atomic(venv / RECORD_NAME, record, indent=2)
    log(f"simulator environment ready: phyre {record['phyre']}, numpy {record['numpy']}, "
        f"Python {record['python']}; one action simulated (status {status})")
    return record
