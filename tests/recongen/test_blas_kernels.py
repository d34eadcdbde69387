"""OpenBLAS's kernels are pinned before numpy loads, in every process a job starts, so a seed's grasp labels
do not depend on which x86-64 CPU made them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from recongen.blas_kernels import PINNED_CORE, has_avx2_fma
from tests.conftest import REPO

pytestmark = pytest.mark.skipif(not has_avx2_fma(), reason="the pin is for x86-64 CPUs with AVX2 and FMA")

REPORT = (
    "import json, os, threadpoolctl; "
    "print(json.dumps({'env': os.environ.get('OPENBLAS_CORETYPE'), 'cores': sorted({i.get('architecture') "
    "for i in threadpoolctl.threadpool_info() if i['internal_api'] == 'openblas'})}))"
)


def _python(code: str, file: bool = False, **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    clean["PYTHONPATH"] = str(REPO)
    done = subprocess.run(
        [sys.executable, *([] if file else ["-c"]), code],
        env={**clean, **env},
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return {**json.loads(done.stdout.splitlines()[-1]), "stderr": done.stderr}


def test_importing_the_package_pins_haswell_kernels_for_numpy_and_its_workers() -> None:
    got = _python("import pipelines, numpy; " + REPORT)
    assert got["env"] == PINNED_CORE  # what spawned workers inherit
    assert got["cores"] == [PINNED_CORE]


def test_a_spawned_worker_runs_the_pinned_kernels(tmp_path: Path) -> None:
    script = tmp_path / "probe.py"  # spawn re-imports the main module: it needs a file
    script.write_text(
        "import json, multiprocessing as mp, recongen\n"
        "def probe():\n"
        "    import numpy, threadpoolctl\n"
        "    return sorted({i.get('architecture') for i in threadpoolctl.threadpool_info()})\n"
        "if __name__ == '__main__':\n"
        "    with mp.get_context('spawn').Pool(1) as pool:\n"
        "        print(json.dumps({'cores': pool.apply(probe)}))\n"
    )
    assert _python(str(script), file=True)["cores"] == [PINNED_CORE]


def test_the_users_own_core_type_is_kept() -> None:
    assert _python("import recongen, numpy; " + REPORT, OPENBLAS_CORETYPE="Prescott")["env"] == "Prescott"


def test_numpy_loaded_first_is_warned_about_and_left_alone() -> None:
    got = _python("import warnings; warnings.simplefilter('always'); import numpy, recongen; " + REPORT)
    assert got["env"] is None
    assert "numpy was imported before recon-grasp" in got["stderr"]
