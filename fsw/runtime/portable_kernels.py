"""Same bits on every x86-64 machine: the numeric kernels numpy and OpenBLAS pick, pinned.

OpenBLAS (numpy's and scipy's copies) picks its kernels for the CPU it finds at load time, and
numpy dispatches its ufunc loops the same way. On a machine with AVX-512 both pick code whose
results differ in the last bits from an AVX2 machine's, in a law's commands and more in an
ill-conditioned gain design (docs/replay.md). A log must verify bit for bit on whatever machine
replays it, so on x86-64 CPUs that have AVX2 and FMA (every current server CPU)
:func:`pin_portable_kernels` pins both libraries to their AVX2 code: OpenBLAS's ``Haswell``
kernels and numpy without its AVX-512 loops. The matrices here have a few rows: the wider
kernels bring them no speed.

The pins are environment variables read when the libraries load, so they must be set before
numpy is first imported: the ``fsw`` package calls :func:`pin_portable_kernels` on import, the
``sim``, ``replay``, ``config`` and ``thetad`` packages import ``fsw`` first, and child processes
(the HIL flight process, campaign workers, the log writer) inherit the pins. A value the user
set is kept. Other machines (aarch64, CPUs without AVX2) keep their libraries' own choice, as
does ``THETAD_NATIVE_KERNELS=1``; :func:`kernel_report` says what is in force, and the run's
log records it (``run.numerics``) so that ``thetad verify`` can say why a log from another
machine differs.
"""

from __future__ import annotations

import os
import platform
import sys

#: OpenBLAS's AVX2 + FMA kernels (``OPENBLAS_CORETYPE``)
BLAS_CORE = "Haswell"
#: numpy's AVX-512 dispatch targets: the names of numpy 2.4 on, and of the releases before (numpy
#: warns of a name it does not know, so only the names of the installed release are given)
NUMPY_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"
NUMPY_AVX512_BEFORE_2_4 = "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL"
#: set to 1 to keep the libraries' own kernels (then logs verify bit for bit only on like CPUs)
OPT_OUT = "THETAD_NATIVE_KERNELS"


def numpy_avx512_names() -> str:
    """The AVX-512 target names of the installed numpy, read from its metadata (no import)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        major, minor = (int(p) for p in version("numpy").split(".")[:2])
    except (PackageNotFoundError, ValueError):
        return NUMPY_AVX512
    return NUMPY_AVX512 if (major, minor) >= (2, 4) else NUMPY_AVX512_BEFORE_2_4


def cpu_flags() -> set[str]:
    """The first CPU's feature flags (Linux ``/proc/cpuinfo``); empty where it cannot be read."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("flags"):
                    return set(line.partition(":")[2].split())
    except OSError:
        pass
    return set()


def pin_portable_kernels() -> bool:
    """Pin OpenBLAS and numpy to their AVX2 code (module docstring). Returns True when the pins
    are (or already were) in the environment before numpy loaded; False on machines they do not
    apply to, or when numpy was imported first (then nothing is changed)."""
    if "numpy" in sys.modules:
        return os.environ.get("OPENBLAS_CORETYPE") == BLAS_CORE
    if os.environ.get(OPT_OUT, "") not in ("", "0"):
        return False
    if platform.machine().lower() not in ("x86_64", "amd64") or not {"avx2", "fma"} <= cpu_flags():
        return False
    os.environ.setdefault("OPENBLAS_CORETYPE", BLAS_CORE)
    os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", numpy_avx512_names())
    return os.environ["OPENBLAS_CORETYPE"] == BLAS_CORE


def kernel_report() -> dict[str, str]:
    """What decides the last bits of this process's numbers: the OpenBLAS kernels in force, the
    numpy dispatch targets disabled, and the library versions."""
    import numpy
    import scipy
    from threadpoolctl import threadpool_info

    blas = sorted({f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')}"
                   for i in threadpool_info() if i.get("user_api") == "blas"})
    report = {"machine": platform.machine(), "blas": "; ".join(blas),
              "numpy": numpy.__version__, "scipy": scipy.__version__,
              "numpy_disabled": os.environ.get("NPY_DISABLE_CPU_FEATURES", "")}
    numba = sys.modules.get("numba")
    if numba is not None:
        report["numba"] = numba.__version__
    return report
