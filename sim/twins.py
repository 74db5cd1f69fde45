"""The numerics twins: every computation written twice, a readable reference and a compiled
path, in one table.

A twin exists for speed alone: the reference (numpy, scipy) says what is computed, the compiled
path (numba) computes it on the flight or truth path. Decision rules are never twins: they are
written once and compiled from their one source (:mod:`fsw.executive.rules`). Each entry names both
functions by their dotted paths, the switch that chooses between them, the built-in scenarios
that fly it, and its contract:

* ``bits``: the two paths give the same bits (same operations in the same order);
* ``rtol``: they agree to ``rtol`` relative (or ``rtol`` absolute near zero) on every command and
  final state; they differ by rounding (a compiled loop sums in another order than BLAS).

``tests/test_twins.py`` flies each entry both ways on each of its scenarios and holds the
contract; a twin added to the code without an entry here has no such test. (The consensus
error's compiled form, ``fsw.formation.consensus_native.consensus_error``, has no switch: every
run takes it; ``tests/test_consensus.py`` holds it to its readable definition.)

Switches: a scenario key with its (reference, compiled) values, or ``"compiled_tick"``: the
executive's compiled tick (:mod:`fsw.executive.compiled_tick`) against its rate groups' tasks, which no key
chooses (the executive takes the compiled tick wherever it serves).
"""

from __future__ import annotations

from dataclasses import dataclass

CONTRACTS = ("bits", "rtol")


@dataclass(frozen=True)
class Twin:
    """The computations one switch moves from their readable references to compiled paths."""

    #: what is computed
    name: str
    #: (readable reference, compiled path) pairs, as dotted paths (module, then attributes)
    pairs: tuple[tuple[str, str], ...]
    #: the switch: a scenario key, or "compiled_tick"
    switch: str
    #: the switch's values for the reference and the compiled paths (a key's)
    values: tuple[object, object]
    #: the built-in scenarios (with their short-run overrides) that fly it
    scenarios: tuple[tuple[str, tuple[tuple[str, object], ...]], ...]
    contract: str
    rtol: float = 0.0


_2D = ("benchmark2d", (("tf", 1.0),))
_RLV = ("rlv", ())
_J2 = ("j2formation", (("horizon", ""), ("tf", 600.0)))
_CONSENSUS = ("consensus", (("tf", 2.0),))
_NUMPY_NUMBA = ("numpy", "numba")

#: The contracts tests/test_twins.py holds on each entry's scenarios (every key else its
#: default, overrun "none"): the law's kernels to rtol 1e-9; the flight model's A(x), B(x), the
#: law's own and the truth's integration to rtol 1e-12 (their libm calls are numpy's on one
#: side, LLVM's on the other, so the same bits are not promised); the θ-D filter to rtol 1e-7
#: (measured: commands and costs ≤ 5.5e-10 apart, the summary's NEES ≤ 8e-9: it divides by a P
#: of condition ~1e8 when γ and α are not measured); the compiled tick bit for bit.
TWINS: tuple[Twin, ...] = (
    Twin("the continuous θ-D step: T0 carried to the exact time-to-go, T1 ... Tn, the command",
         (("fsw.laws.thetad.ThetaDLaw._series_numpy", "fsw.laws.thetad_kernel.thetad_series"),
          ("fsw.laws.thetad.t0_from_row", "fsw.laws.thetad_kernel.t0_from_row")),
         "kernel", _NUMPY_NUMBA, (_2D, _RLV, _J2), "rtol", 1e-9),
    Twin("the discrete θ-D step: the sampled model, the Riccati map series, P0 carried",
         (("fsw.laws.thetad_discrete.DiscreteThetaDLaw._series_numpy",
           "fsw.laws.thetad_discrete_kernel.discrete_step"),
          ("fsw.gains.sampling.sample", "fsw.laws.thetad_discrete_kernel.zoh"),
          ("fsw.laws.thetad_discrete._carried_p0", "fsw.laws.thetad_discrete_kernel.carried_p0")),
         "kernel", _NUMPY_NUMBA,
         (("benchmark2d", (("tf", 1.0), ("discrete", True))),
          ("rlv", (("discrete", True), ("rate", 20.0)))), "rtol", 1e-9),
    Twin("the θ-D filter's propagation: the frozen hold, the dual Riccati map's series",
         (("fsw.estimation.thetad_filter.ThetaDFilter.covariance",
           "fsw.estimation.thetad_filter_kernel.propagate"),
          ("fsw.estimation.thetad_filter.frozen_hold", "fsw.laws.thetad_discrete_kernel.zoh")),
         "kernel", _NUMPY_NUMBA,
         (("rlv", (("estimator", "thetad"), ("t_max", 6.0),
                   ("sensor", {"noise_std": [1.0, 0.002, 2.0, 0.002], "seed": 3}))),
          ("rlv", (("estimator", "thetad"), ("t_max", 6.0), ("navigation", {"measured": ["v", "h"]}),
                   ("sensor", {"noise_std": [1.0, 0.002, 2.0, 0.002], "seed": 3})))),
         "rtol", 1e-7),
    Twin("the flight model's A(x), B(x)",
         (("fsw.plants.benchmark2d.Benchmark2D.A", "fsw.plants.benchmark2d_native.a_native"),
          ("fsw.plants.rlv.RlvDownrange.A", "fsw.plants.rlv_native.a_native_4"),
          ("fsw.plants.j2_formation.J2Tracking.A", "fsw.plants.j2_native.a_matrix")),
         "model_kernel", _NUMPY_NUMBA, (_2D, _RLV, _J2), "rtol", 1e-12),
    Twin("A(x), B(x) evaluated inside the law's compiled step",
         (("fsw.plants.rlv.RlvDownrange.A", "fsw.native.sdc.call_sdc"),),
         "sdc_kernel", _NUMPY_NUMBA, (_2D, _RLV, _J2), "rtol", 1e-12),
    Twin("the truth's integration: RK4 substeps and the running cost",
         (("sim.truth.plant_truth.PlantTruth.propagate", "sim.truth.plant_native.cycle_for"),
          ("sim.truth.rlv.RlvTruth.propagate", "sim.truth.rlv_native.rlv_cycle"),
          ("sim.truth.formation.FormationTruth.propagate",
           "sim.truth.formation_native.formation_cycle")),
         "truth_kernel", _NUMPY_NUMBA, (_2D, _RLV, _J2, _CONSENSUS), "rtol", 1e-12),
    Twin("the executive's tick up to the command: the groups' tasks and the compiled tick",
         (("fsw.executive.flight_executive.FlightExecutive._control_task", "fsw.executive.compiled_tick.flight_tick"),),
         "compiled_tick", ("off", "on"), (_2D, _RLV, _J2, _CONSENSUS), "bits"),
)
