"""Shared fixtures: small plants used only by the tests."""

from __future__ import annotations

import fsw  # noqa: F401  first: pins the numeric kernels before numpy loads (fsw.runtime.portable_kernels)
from fsw.runtime.blas import pin_single_thread

# one BLAS thread in every test process and the processes the tests start, as in the flight
# process, before numpy loads BLAS: with a worker per core (pytest-xdist) BLAS's own threads
# oversubscribe the cores (the 2-D benchmark's FSDRE test: 22 s in the suite, 6 s so)
pin_single_thread()

import os

# the design cache off for the suite (each test designs what it flies, as it always has; the
# cache's own tests turn it on in a folder of their own), and for the processes tests start
os.environ["THETAD_DESIGN_CACHE"] = "off"

import numpy as np
import pytest

from fsw.plant import DeclaredSplit, Plant


class LinearPlant(Plant, DeclaredSplit):
    """ẋ = A x + B u with a declared split A0 ≠ A, g0 ≠ B (constant ΔA, Δg): exercises G1, G2."""

    name = "linear_test"
    state_names = ("a", "b", "c")
    state_units = ("1", "1", "1")
    control_names = ("u1", "u2")
    control_units = ("1", "1")
    A_full = np.array([[0.0, 1.0, 0.0], [-1.0, -0.4, 0.3], [0.2, 0.0, -0.8]])
    B_full = np.array([[0.0, 0.1], [1.0, 0.0], [0.1, 1.0]])
    dA = np.array([[0.0, 0.02, 0.0], [-0.03, 0.01, 0.0], [0.0, 0.01, -0.02]])
    dG = np.array([[0.0, 0.01], [0.03, 0.0], [0.0, -0.02]])
    defaults = {"x0": [1.0, 0.5, -0.5], "Q": [1.0, 1.0, 1.0], "R": [1.0, 2.0],
                "S_f": [1.0, 1.0, 1.0], "tf": 40.0, "dt": 0.05}

    def f(self, x):
        return self.A_full @ x

    def A(self, x):
        return self.A_full

    def B(self, x):
        return self.B_full

    def A0(self):
        return self.A_full - self.dA

    def g0(self):
        return self.B_full - self.dG


class StateDependentB(Plant):
    """A nonlinear plant with a state-dependent input matrix and a removable singularity
    (sin(x1)/x1 at x1 = 0), for the factorization check and the G1/G2 path."""

    name = "sdb_test"
    state_names = ("x1", "x2")
    state_units = ("rad", "rad/s")
    control_names = ("torque",)
    control_units = ("1/s^2",)
    defaults = {"x0": [0.5, 0.0], "Q": [1.0, 1.0], "R": [1.0], "S_f": [1.0, 1.0],
                "tf": 3.0, "dt": 0.01}

    def f(self, x):
        return np.array([x[1], -np.sin(x[0]) - 0.1 * x[1]])

    def A(self, x):
        s = 1.0 if x[0] == 0.0 else np.sin(x[0]) / x[0]
        return np.array([[0.0, 1.0], [-s, -0.1]])

    def B(self, x):
        return np.array([[0.0], [1.0 + 0.2 * np.cos(x[0])]])


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def design_for_plant(plant, n_terms=5, x0=None, **kwargs):
    """Gain table of a test plant from its defaults (declared split, else A(x0), B(x0))."""
    from fsw.gains.design import DesignInputs, design_gain_table
    from fsw.plant import constant_split
    from fsw.weights import Weights

    d = plant.defaults
    x0 = np.asarray(d["x0"] if x0 is None else x0, dtype=float)
    a0, g0 = constant_split(plant, x0)
    weights = Weights.from_config(d["Q"], d["R"], d["S_f"], plant.n, plant.m)
    inputs = DesignInputs(plant_name=plant.name, a0=a0, g0=g0, weights=weights,
                          dt_ns=int(round(d["dt"] * 1e9)), tf_ns=int(round(d["tf"] * 1e9)),
                          n_terms=n_terms, **kwargs)
    return design_gain_table(inputs)


def rlv_logs_of_both_laws(tmp_path, capsys, t_max):
    """MCAP logs of the RLV flown by θ-D and by FSDRE for ``t_max`` s (tmp_path/<law>/run.mcap),
    in that order; the runs' console output is swallowed."""
    from sim.app.main import main

    logs = []
    for law in ("thetad", "fsdre"):
        out = tmp_path / law
        assert main(["run", "rlv", "--set", f"t_max={t_max}", "--controller", law,
                     "--out-dir", str(out)]) == 0
        logs.append(out / "run.mcap")
    capsys.readouterr()
    return logs
