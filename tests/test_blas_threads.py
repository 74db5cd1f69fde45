"""One BLAS thread: in the flight process (fsw.runtime.blas.pin_single_thread, what the CLI calls) and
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


def _pools_in_a_child(code: str) -> str:
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, timeout=120)
    return out.stdout.strip()


_POOLS = ("from threadpoolctl import threadpool_info\n"
          "print(sorted({(p['filepath'].rsplit('/', 1)[-1], p['num_threads'])"
          " for p in threadpool_info() if p['user_api'] == 'blas'}))\n")


def test_pin_single_thread_pins_the_blas_loaded_before_it_and_after_it():
    """numpy's OpenBLAS is loaded when the flight process pins; scipy's (its own copy, in
    today's wheels) loads later, as at a campaign worker's first case: both run one thread,
    and so do a child process's."""
    code = ("import numpy\n"
            "from fsw.runtime.blas import pin_single_thread\n"
            "pin_single_thread()\n"
            "import scipy.linalg\n" + _POOLS +
            "import subprocess, sys\n"
            "print(subprocess.run([sys.executable, '-c', 'import numpy, scipy.linalg\\n'"
            " + " + repr(_POOLS) + "], capture_output=True, text=True).stdout.strip())\n")
    own, child = _pools_in_a_child(code).splitlines()
    for pools in (own, child):
        threads = [t for _, t in eval(pools)]        # noqa: S307  (our own printout)
        assert threads and set(threads) == {1}, pools
