"""Offline gain-table design for the θ-D law (seed Algorithm 1, lines 1–3, and the offline part
of step (2)).

Policy for ill-conditioned cycles (documented in docs/method.md): a cycle whose Lyapunov operator
has condition number above ``cond_max`` (or is singular), or whose eigenvector matrix has
condition number above ``kappa_max``, is marked unusable. Under ``ill_conditioned = "t0_only"``
(the default) the θ-D law uses T0 alone on such cycles (the LQ law of the constant split) and
reports the degradation; under ``"error"`` design fails and names the first bad cycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fsw.errors import DesignError
from fsw.gains import lyapunov
from fsw.gains.table import FORMAT_VERSION, GainTable
from fsw.weights import Weights

ILL_CONDITIONED_POLICIES = ("t0_only", "error")


@dataclass(frozen=True)
class DesignInputs:
    """Everything a gain table is designed from.

    Attributes
    ----------
    plant_name : str
    plant_params : dict
        The plant's resolved physical parameters (recorded, not used by the design).
    a0, g0 : arrays (n, n), (n, m)
        Constant split of the SDC factorization.
    weights : Weights
    dt_ns, tf_ns : int
        Grid step and horizon in nano-units of the schedule variable (integer ns for time,
        nano-feet for the RLV's downrange); dt divides tf.
    n_terms : int
        Series terms T0 … T(n_terms−1) the law will evaluate.
    schedule : (str, str)
        Independent variable and unit of the grid (recorded in the table's metadata).
    d_terms : bool
        Use the D terms ε_n(t) = 1 − k e^{−l t}; otherwise ε_n ≡ 1.
    d_k : float or "auto"
        k; "auto" is the seed's 1 − 1/‖T0 A0 + A0ᵀ T0‖₂ evaluated at t0.
    d_l : float
        l, 1/s.
    cond_max, kappa_max : float
        Conditioning limits of the per-cycle Lyapunov factorization.
    ill_conditioned : str
        Policy for cycles beyond the limits: "t0_only" or "error".
    form : str
        "continuous" (the seed's law) or "discrete": the law designed for the plant and cost
        sampled with a zero-order hold over one grid step (docs/method.md, "Discrete-time θ-D").
    """

    plant_name: str
    a0: np.ndarray
    g0: np.ndarray
    weights: Weights
    dt_ns: int
    tf_ns: int
    n_terms: int = 3
    d_terms: bool = False
    d_k: float | str = "auto"
    d_l: float = 0.1
    cond_max: float = 1e12
    kappa_max: float = 1e8
    ill_conditioned: str = "t0_only"
    plant_params: dict[str, Any] = field(default_factory=dict)
    schedule: tuple[str, str] = ("t", "s")
    form: str = "continuous"
    #: discrete form only: the plant's time-varying reference model, ``dynamics(t, z) -> (A, B,
    #: u_ff, ż)`` and its context at t = 0 (None: sample the constant split)
    reference_dynamics: Any = None
    reference_z0: Any = None


FORMS = ("continuous", "discrete")


def eps_column(k: float, l: float, s: np.ndarray) -> np.ndarray:
    """The D-term factor ε(s) = 1 − k e^{−l s} at the rows' schedule values ``s`` (seed eq.
    2.26's k_n e^{−l_n t}, the same for every term); k = 0 gives ε ≡ 1."""
    return 1.0 - k * np.exp(-l * s)


def check_stabilizable(a0: np.ndarray, g0: np.ndarray) -> None:
    """PBH test: every eigenvalue λ of A0 with Re λ ≥ 0 has rank [A0 − λI, g0] = n.

    Raises
    ------
    DesignError
        Naming the first uncontrollable non-stable mode.
    """
    n = a0.shape[0]
    for lam in np.linalg.eigvals(a0):
        if lam.real < -1e-12:
            continue
        pencil = np.hstack([a0 - lam * np.eye(n), g0.astype(complex)])
        s = np.linalg.svd(pencil, compute_uv=False)
        if s[-1] <= 1e-10 * max(1.0, s[0]):
            raise DesignError(f"(A0, g0) is not stabilizable: the mode λ = {lam:.6g} is "
                              f"uncontrollable (condition C3 of the seed)")


def design_gain_table(inputs: DesignInputs) -> GainTable:
    """Design the θ-D gain table on the flight cycle grid.

    Raises
    ------
    DesignError
        When (A0, g0) is not stabilizable, T0 is not finite, or a cycle is ill-conditioned
        under the ``"error"`` policy.
    """
    from fsw.gains.riccati import integrate_backward_dre   # scipy: loaded only to design

    if inputs.ill_conditioned not in ILL_CONDITIONED_POLICIES:
        raise DesignError(f"key 'ill_conditioned': {inputs.ill_conditioned!r}, expected one of "
                          f"{list(ILL_CONDITIONED_POLICIES)}")
    if inputs.dt_ns <= 0 or inputs.tf_ns <= 0 or inputs.tf_ns % inputs.dt_ns:
        raise DesignError(f"dt = {inputs.dt_ns} ns must be positive and divide tf = "
                          f"{inputs.tf_ns} ns")
    a0 = np.asarray(inputs.a0, dtype=float)
    g0 = np.asarray(inputs.g0, dtype=float)
    w = inputs.weights
    check_stabilizable(a0, g0)
    n, m = g0.shape
    cycles = inputs.tf_ns // inputs.dt_ns
    t_ns = np.arange(cycles + 1, dtype=np.int64) * inputs.dt_ns
    t_s = t_ns * 1e-9
    r_inv = np.linalg.inv(w.R)
    g0_weight = g0 @ r_inv @ g0.T
    if inputs.form not in FORMS:
        raise DesignError(f"key 'discrete': form {inputs.form!r}, expected one of {list(FORMS)}")
    extra: dict[str, np.ndarray] = {}
    if inputs.form == "discrete":
        t0, a_cl, extra = _discrete_rows(inputs, a0, g0, w, cycles, inputs.dt_ns * 1e-9)
        operator = "stein"
    else:
        t0 = integrate_backward_dre(a0, g0_weight, w.Q, w.S_f, t_s)
        # one stacked product (the bits of a product per row, tested), no list of K small arrays
        a_cl = a0 - g0_weight @ t0[:cycles]
        operator = "lyapunov"
    v, w_inv, m_inv, cond, kappa = lyapunov.factorize_stack(a_cl, operator=operator)
    usable = (cond <= inputs.cond_max) & (kappa <= inputs.kappa_max)
    if inputs.ill_conditioned == "error" and not np.all(usable):
        k = int(np.argmin(usable))
        raise DesignError(f"cycle {k} (t = {t_s[k]:.6g} s): Lyapunov operator condition "
                          f"{cond[k]:.3g} (limit {inputs.cond_max:.3g}), eigenvector condition "
                          f"{kappa[k]:.3g} (limit {inputs.kappa_max:.3g})")
    m_inv[~usable] = 0.0

    if inputs.d_terms:
        if inputs.d_k == "auto":
            d_k = 1.0 - 1.0 / float(np.linalg.norm(t0[0] @ a0 + a0.T @ t0[0], 2))
        else:
            d_k = float(inputs.d_k)
        eps_col = eps_column(d_k, inputs.d_l, t_s[:cycles])
    else:
        d_k = 0.0
        eps_col = np.ones(cycles)
    eps = np.repeat(eps_col[:, None], max(inputs.n_terms - 1, 0), axis=1)

    meta = {
        **({"form": "discrete", "sample_step": inputs.dt_ns * 1e-9,
            "sampled_model": "split" if inputs.reference_dynamics is None else "reference"}
           if inputs.form == "discrete" else {}),       # continuous tables: no key (old hashes)
        "format_version": FORMAT_VERSION,
        "plant": inputs.plant_name,
        "plant_params": dict(inputs.plant_params),
        "schedule": {"variable": inputs.schedule[0], "unit": inputs.schedule[1]},
        "dt_ns": int(inputs.dt_ns),
        "tf_ns": int(inputs.tf_ns),
        "n": int(n),
        "m": int(m),
        "n_terms": int(inputs.n_terms),
        "d_terms": bool(inputs.d_terms),
        "d_k": float(d_k),
        "d_l": float(inputs.d_l),
        "cond_max": float(inputs.cond_max),
        "kappa_max": float(inputs.kappa_max),
        "ill_conditioned": inputs.ill_conditioned,
        "unusable_cycles": int(np.count_nonzero(~usable)),
    }
    arrays = {
        "t_ns": t_ns, "T0": t0, "lyap_v": v, "lyap_w": w_inv, "lyap_m": m_inv,
        "lyap_cond": cond, "lyap_kappa_v": kappa, "usable": usable, "eps": eps,
        "a0": a0, "g0": g0, "r_inv": r_inv, "q": w.Q, "s_f": w.S_f, **extra,
    }
    return GainTable(meta=meta, arrays=arrays)


def _discrete_rows(inputs: DesignInputs, a0: np.ndarray, g0: np.ndarray, w: Weights,
                   cycles: int, h: float) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The discrete law's rows: the sampled split of every interval (:mod:`fsw.gains.
    sampled_model`: the constant split, or the plant's reference model integrated along its
    predicted context), P0_0 … P0_N from the finite-horizon discrete Riccati recursion on it,
    and the closed loops Φcl_k = Φ0_k − Γ0_k K0_k (K0_k from P0_{k+1}) whose Stein operators the
    series terms invert."""
    from fsw.gains.discrete_riccati import backward_recursion, riccati_step
    from fsw.gains.sampled_model import constant_rows, reference_rows

    if inputs.reference_dynamics is None:
        rows = constant_rows(a0, g0, w.Q, w.R, h, cycles)
    else:
        rows = reference_rows(inputs.reference_dynamics, inputs.reference_z0, w.Q, w.R, h, cycles)
    mats = [rows[k] for k in ("phi0", "gamma0", "q_d", "m_d", "r_d")]
    p0 = backward_recursion(*mats, w.S_f, cycles)
    n = a0.shape[0]
    phi_cl = np.zeros((cycles, n, n))
    for k in range(cycles):
        _, gain = riccati_step(p0[k + 1], *(mat[k] for mat in mats))
        phi_cl[k] = mats[0][k] - mats[1][k] @ gain
    return p0, phi_cl, rows
