"""One BLAS thread: in the flight process (fsw.blas.pin_single_thread, what the CLI calls) and
in the suite's processes (tests/conftest.py sets it before numpy loads)."""

from __future__ import annotations

import os
import subprocess
import sys


def test_the_suites_processes_run_one_blas_thread():
    import scipy.linalg  # noqa: F401  (its own OpenBLAS too)
    from threadpoolctl import threadpool_info

    pools = [(p["internal_api"], p["num_threads"]) for p in threadpool_info()
             if p["user_api"] == "blas"]
    assert pools and all(threads == 1 for _, threads in pools), pools


def test_pin_single_thread_pins_every_blas_pool_loaded_before_it():
    code = ("import numpy, scipy.linalg\n"
            "from fsw.blas import pin_single_thread\n"
            "print(sorted(set(pin_single_thread().values())))\n")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.strip() == "[1]", out.stdout + out.stderr
