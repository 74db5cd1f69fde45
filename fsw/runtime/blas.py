"""Pin BLAS to one thread in the flight process.

The flight step multiplies matrices of a few rows: BLAS threads add scheduling jitter and no
speed. Call :func:`pin_single_thread` once at process start (the CLI does), before any timing.

OpenBLAS reads its thread count when it loads, and numpy and scipy each load their own copy
(scipy's often later, at the first ``scipy.linalg`` import). So the pin is two things: the
libraries loaded already are limited now (threadpoolctl), and ``OPENBLAS_NUM_THREADS=1`` is set
in the environment for those that load later in this process and for the processes it starts
(the log writer, the HIL flight process, campaign workers). The limit alone reaches only the
copies loaded already; the variable covers copies loaded later: a campaign worker's scipy, the
suite's workers'. The variable is set to 1 whatever it held (the flight process runs one
thread), and stays set for the rest of the process: a program that calls this, as a library
user might through a campaign case run in its own process, starts its later children with one
BLAS thread too.
"""

from __future__ import annotations

import os

_LIMITER = None
#: the environment variable OpenBLAS reads its thread count from when it loads
THREADS_VARIABLE = "OPENBLAS_NUM_THREADS"


def pin_single_thread() -> dict[str, int]:
    """One BLAS thread for the rest of the process and its children: every loaded BLAS/OpenMP
    pool limited to one thread, and :data:`THREADS_VARIABLE` set to 1 for BLAS libraries that
    load later (module docstring). Safe to call again.

    Returns
    -------
    dict
        ``{library internal_api: threads}`` as reported by threadpoolctl after pinning (empty
        when no BLAS is loaded yet: it will load with one thread).
    """
    global _LIMITER
    from threadpoolctl import threadpool_info, threadpool_limits

    os.environ[THREADS_VARIABLE] = "1"
    if _LIMITER is None:
        _LIMITER = threadpool_limits(limits=1)
    return {info["internal_api"]: info["num_threads"] for info in threadpool_info()}
