"""The numeric kernels are pinned before numpy loads, so a log verifies bit for bit on any
x86-64 machine with AVX2; a log from other kernels is told apart, not silently failed."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from fsw.runtime.portable_kernels import BLAS_CORE, cpu_flags, numpy_avx512_names, pin_portable_kernels

AVX2 = {"avx2", "fma"} <= cpu_flags()
needs_avx2 = pytest.mark.skipif(not AVX2, reason="the pins apply to x86-64 CPUs with AVX2 + FMA")

REPORT = ("import {first}, json; from fsw.runtime.portable_kernels import kernel_report; import scipy.linalg; "
          "print(json.dumps(kernel_report()))")


def _report(first: str, **env: str) -> dict:
    clean = {k: v for k, v in os.environ.items()
             if k not in ("OPENBLAS_CORETYPE", "NPY_DISABLE_CPU_FEATURES")}
    out = subprocess.run([sys.executable, "-c", REPORT.format(first=first)], check=True,
                         capture_output=True, text=True, env={**clean, **env}).stdout
    return json.loads(out)


@needs_avx2
def test_importing_thetad_packages_first_pins_openblas_and_numpy_to_avx2_code():
    for first in ("fsw", "sim", "replay", "config"):
        report = _report(first)
        assert report["blas"].count(BLAS_CORE) >= 2, report        # numpy's and scipy's OpenBLAS
        assert report["numpy_disabled"] == numpy_avx512_names()


@needs_avx2
def test_numpy_knows_every_name_it_is_asked_to_disable():
    """numpy warns of a dispatch name it does not know: under -W error that would stop it."""
    subprocess.run([sys.executable, "-W", "error", "-c", "import fsw, numpy"], check=True,
                   env={k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"})


def test_the_opt_out_keeps_the_libraries_own_kernels():
    assert _report("fsw", THETAD_NATIVE_KERNELS="1")["numpy_disabled"] == ""


@needs_avx2
def test_a_users_own_choice_is_kept_and_numpy_first_changes_nothing():
    assert "Sandybridge" in _report("fsw", OPENBLAS_CORETYPE="Sandybridge")["blas"]
    numpy_first = _report("numpy")
    assert numpy_first["numpy_disabled"] == ""                       # too late: left alone
    assert pin_portable_kernels() is True                            # this process: conftest pinned


@needs_avx2
def test_verify_names_the_kernels_when_a_log_from_other_kernels_differs(tmp_path):
    """The FSDRE's commands move in their last bits with OpenBLAS's kernels (Sandybridge: no FMA)."""
    log = tmp_path / "other.mcap"
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
    subprocess.run([sys.executable, "-m", "sim.app.main", "run", "benchmark2d", "--set", "tf=0.05",
                    "--set", 'controller="fsdre"', "--out", str(log), "--out-dir", str(tmp_path)],
                   check=True, capture_output=True, env={**env, "OPENBLAS_CORETYPE": "Sandybridge"})
    from sim.app.main import main

    verify = subprocess.run([sys.executable, "-m", "sim.app.main", "verify", str(log), "--json"],
                            capture_output=True, text=True)
    report = json.loads(verify.stdout)
    assert verify.returncode == 4 and not report["ok"]
    assert "blas" in report["numerics_differ"]
    there, here = report["numerics_differ"]["blas"]
    assert "Sandybridge" in there and BLAS_CORE in here
    text = subprocess.run([sys.executable, "-m", "sim.app.main", "verify", str(log)],
                          capture_output=True, text=True).stdout
    assert "other numeric kernels" in text and "--rtol" in text
    assert main(["verify", str(log), "--rtol", "1e-12"]) == 0       # the same law, to rounding
