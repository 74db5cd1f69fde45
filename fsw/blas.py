"""Pin BLAS to one thread in the flight process.

The flight step multiplies matrices of a few rows: BLAS threads add scheduling jitter and no
speed. Call :func:`pin_single_thread` once at process start (the CLI does), before any timing.
"""

from __future__ import annotations

_LIMITER = None


def pin_single_thread() -> dict[str, int]:
    """Limit every loaded BLAS/OpenMP pool to one thread for the rest of the process.

    Returns
    -------
    dict
        ``{library internal_api: threads}`` as reported by threadpoolctl after pinning.
    """
    global _LIMITER
    from threadpoolctl import threadpool_info, threadpool_limits

    if _LIMITER is None:
        _LIMITER = threadpool_limits(limits=1)
    return {info["internal_api"]: info["num_threads"] for info in threadpool_info()}
