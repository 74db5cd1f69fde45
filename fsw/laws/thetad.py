"""The finite-time θ-D law: the online step (docs/method.md, seed eqs. 2.19–2.29).

At cycle k, with T0 = T0(t_k) and the factorized Lyapunov operator L_k(T) = T Acl + Aclᵀ T from the
gain table, and ΔA = (A(x) − A0)/θ, Δg = (B(x) − g0)/θ:

    G0 = g0 R⁻¹ g0ᵀ,  G1 = g0 R⁻¹ Δgᵀ + Δg R⁻¹ g0ᵀ,  G2 = Δg R⁻¹ Δgᵀ
    RHS1 = −(T0 ΔA + ΔAᵀ T0) + T0 G1 T0
    RHSn = −(T(n−1) ΔA + ΔAᵀ T(n−1)) + Σ_{j=1}^{n−1} Tj G0 T(n−j)
           + Σ_{j=0}^{n−1} Tj G1 T(n−1−j) + Σ_{j=0}^{n−2} Tj G2 T(n−2−j)
    Tn = L_k⁻¹(εn(t_k) · RHSn)
    u  = −R⁻¹ B(x)ᵀ Σ_n θⁿ Tn x

θ is bookkeeping: θⁿ Tn does not depend on θ (up to rounding). Online work is small matrix
products only: no Riccati solve, no inverse, no factorization.

Runtime guard (``guard``), tested on ‖θⁿ Tn‖_F against ‖θⁿ⁻¹ Tn−1‖_F and on finiteness:

* ``"truncate"`` (default): drop the first term that grows (or is not finite) and all later
  terms, on this cycle only;
* ``"hold"``: on the first trip, latch the last good total gain Σ θⁿ Tn and use it for the rest of
  the run (kept for comparison; it can be dangerous, see docs/method.md);
* ``"off"``: no guard (the seed's behaviour).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fsw.errors import ConfigError
from fsw.gains.lyapunov import solve as lyapunov_solve
from fsw.gains.table import GainTable
from fsw.laws.base import (GUARD_HELD, GUARD_NONE, GUARD_TRUNCATED, GUARD_UNUSABLE,
                           GUARD_UNUSABLE_HELD,
                           StepResult)
from fsw.laws.sample_point import FREEZE_POINTS
from fsw.native.entry import entry_for
from fsw.plant import Plant, compiled_sdc_of
from fsw.laws.rules import t0_origin

GUARD_POLICIES = ("truncate", "hold", "off")
GUARD_MEASURES = ("matrix", "control")
UNUSABLE_POLICIES = ("t0_only", "hold_gain")
KERNELS = ("numba", "numpy")
#: Where between gain rows the law takes its time-to-go (docs/method.md, "Time-to-go"): at the
#: frame's exact schedule position ("exact", default), or at the nearest row's grid point ("row":
#: what logs recorded without the key replay with).
TIME_TO_GO = ("exact", "row")


@dataclass(frozen=True)
class ThetaDSettings:
    """Online settings of the θ-D law.

    Attributes
    ----------
    n_terms : int
        Terms T0 … T(n_terms−1) (≥ 1, ≤ the table's n_terms). The seed's default is 3.
    theta : float
        The bookkeeping parameter θ ≠ 0.
    guard : str
        Runtime guard policy, one of :data:`GUARD_POLICIES`.
    kernel : str
        "numba" (compiled, default) or "numpy" (reference path); see :data:`KERNELS`.
    guard_measure : str
        Size of a term the guard compares: "matrix", ‖θⁿ Tn‖_F (default), or "control", its
        share of the command ‖R⁻¹B(x)ᵀ θⁿ Tn x‖₂ (see docs/method.md for why it is not the default).
    unusable : str
        On cycles the gain table marks unusable: "t0_only" (T0 alone, default) or "hold_gain"
        (the total gain Σ θⁿ Tn of the last cycle that used the full series, applied to B(x), x).
    time_to_go : str
        "exact" (default): the law's time-to-go is the frame's exact remaining horizon (θ-D: T0
        at that point of the Riccati solution, FSDRE: τ = tf − s); "row": the nearest gain row's.
        Either way the series terms use the nearest row's Lyapunov factor.
    discrete_freeze : str
        Discrete tables only: where A(x), B(x) are frozen over a sample, "midpoint" (default:
        the state predicted half a sample ahead) or "start" (the sample's first state); see
        :mod:`fsw.laws.sample_point`.
    sdc_kernel : str
        "numba" (default): the plant's compiled A(x), B(x) (:meth:`fsw.plant.CompiledModel.native_sdc`)
        evaluated inside the compiled step, where the plant has them on its compiled model;
        "numpy": the plant's A and B methods called around the step (what logs recorded
        without the key replay with).
    """

    n_terms: int = 3
    theta: float = 1.0
    guard: str = "truncate"
    kernel: str = "numba"
    guard_measure: str = "matrix"
    unusable: str = "t0_only"
    time_to_go: str = "exact"
    discrete_freeze: str = "midpoint"
    sdc_kernel: str = "numba"

    def validate(self, table_terms: int) -> None:
        """Raise :class:`ConfigError` naming the bad setting."""
        if isinstance(self.n_terms, bool) or not isinstance(self.n_terms, int) or self.n_terms < 1:
            raise ConfigError(f"key 'n_terms': expected an integer >= 1, got {self.n_terms!r}")
        if self.n_terms > table_terms:
            raise ConfigError(f"key 'n_terms': {self.n_terms} exceeds the gain table's "
                              f"{table_terms} terms")
        if not np.isfinite(self.theta) or self.theta == 0.0:
            raise ConfigError(f"key 'theta': expected a finite non-zero number, got {self.theta!r}")
        for key, choices in (("kernel", KERNELS), ("unusable", UNUSABLE_POLICIES),
                             ("guard_measure", GUARD_MEASURES), ("time_to_go", TIME_TO_GO),
                             ("discrete_freeze", FREEZE_POINTS), ("sdc_kernel", KERNELS),
                             ("guard", GUARD_POLICIES)):
            value = getattr(self, key)
            if value not in choices:
                raise ConfigError(f"key '{key}': {value!r}, expected one of {list(choices)}")


def native_sdc_of(plant: Plant, settings: ThetaDSettings):
    """The plant's compiled A, B for a compiled θ-D step (:mod:`fsw.native.sdc`), checked
    against the plant's sizes, or None: with ``sdc_kernel = "numpy"``, or for a plant without
    them on its current model."""
    if settings.sdc_kernel != "numba":
        return None
    native = compiled_sdc_of(plant)
    return None if native is None else native.check(plant)


class ThetaDLaw:
    """The θ-D law over a gain table. Implements :class:`fsw.laws.base.ControlLaw`.

    Two interchangeable evaluations of the series: ``kernel="numba"`` (compiled, the flight
    default) and ``kernel="numpy"`` (the readable reference, line by line with docs/method.md).
    """

    name = "thetad"

    def __init__(self, plant: Plant, table: GainTable, settings: ThetaDSettings) -> None:
        settings.validate(table.n_terms)
        self.plant = plant
        self.table = table
        self.settings = settings
        self.n_terms = settings.n_terms
        n, m = plant.n, plant.m
        self._m = m
        tab = table.arrays
        self._tab = tab
        self._a0 = np.ascontiguousarray(tab["a0"])
        self._g0 = np.ascontiguousarray(tab["g0"])
        self._r_inv = np.ascontiguousarray(tab["r_inv"])
        self._g0r = self._g0 @ self._r_inv
        self._g0_weight = self._g0r @ self._g0.T
        self._theta_pow = settings.theta ** np.arange(self.n_terms, dtype=float)
        self._hold_gain = settings.unusable == "hold_gain"
        self._guard_mode = 0 if settings.guard == "off" else (
            2 if settings.guard_measure == "control" else 1)
        self._held: np.ndarray | None = None
        self._last_good: np.ndarray | None = None
        self._state_shape = (n,)
        self._terms = np.zeros((self.n_terms, n, n))
        self._norms = np.zeros(self.n_terms)
        self._contrib = np.zeros((self.n_terms, m))
        if settings.kernel == "numba":
            from fsw.laws import thetad_kernel

            self._kernel = thetad_kernel.thetad_series
            #: the kernels' sizes argument: their loop bounds, as constants of their version
            self._sizes = thetad_kernel.sizes_of(n, m)
            try:
                self._packed = thetad_kernel.pack_table(tab, m, getattr(table, "lyap_stack",
                                                                        None))
            except ValueError as exc:
                raise ConfigError(f"key 'kernel': {exc}") from exc
            self._terms, self._out, self._work, self._cwork = thetad_kernel.make_buffers(
                n, self.n_terms, m)
            self._contrib = self._out[:self.n_terms, :m]
            self._norms = self._out[:self.n_terms, m]
            self._summed = True              # u = Σ of the used shares, by the kernel
            self._native = native_sdc_of(plant, settings)
            if self._native is not None:     # T0, A(x), B(x) and the series in one call
                self._kernel = thetad_kernel.thetad_step_native
                self._sdc = self._native.addresses
                self._a_x, self._b_x = np.zeros((n, n)), np.zeros((n, m))
                self._series = self._series_native
                #: the compiled step's entry point, taken at its first call (_series_native)
                self._native_entry = None
            else:
                self._series = self._series_numba
            self._t0_from_row = thetad_kernel.t0_from_row
        else:
            self._native = None
            self._series = self._series_numpy
            self._summed = False
        # T0 between rows (time-to-go "exact"): the carry's scratch [0:6] and its result [6]
        self._t0_buf = np.zeros((7, n, n))
        self._t0_here, self._t0_work = self._t0_buf[6], self._t0_buf[:6]
        self._q = np.ascontiguousarray(tab["q"])
        self._t0_rows = np.ascontiguousarray(tab["T0"])
        self._dt_ns, self._cycles = table.dt_ns, table.cycles
        self._row_substep = table.dt_ns * 1e-9 / ROW_SUBSTEPS
        if self._native is not None:        # the small arrays in one block, the compiled
            self._pack_block()              # step's fixed arguments bound once
            lyap, cyc, mats = self._packed
            self._native_head = (self._sizes, self._sdc, self._native.ctx)
            self._native_grid = (self._t0_rows, self._dt_ns, self._row_substep, self._a0,
                                 self._g0_weight, self._q, lyap, cyc, mats, settings.theta,
                                 self._theta_pow)
            self._native_tail = (self._guard_mode, self._terms, self._out, self._work,
                                 self._cwork, self._a_x, self._b_x, self._t0_buf)
        if self._summed:                     # the command in the output block, as a view
            self._block_parts = (self._out[self.n_terms, :m], self._contrib, self._norms)
        #: whether a compiled caller may run the compiled step inside its own call
        #: (:attr:`compiled_tick_parts`: the plant's compiled A, B, under a guard and an
        #: unusable-row policy that keep no gain across cycles)
        self.compiled_tick_reason = next((why for ok, why in (
            (self._native is not None, "the law's step is not one compiled call (the kernel, "
                                       "sdc_kernel or model_kernel is 'numpy', or the plant "
                                       "has no compiled A(x), B(x))"),
            (settings.guard != "hold", "guard 'hold' keeps a gain across cycles"),
            (not self._hold_gain, "unusable 'hold_gain' keeps a gain across cycles"))
            if not ok), None)
        #: (the reason it may not: None when it may)
        self.compiled_tick_ready = self.compiled_tick_reason is None

    def _pack_block(self) -> None:
        """Move the small fixed arrays and the buffers into one block
        (:func:`fsw.laws.thetad_kernel.pack_block`; the same values) and keep its views as
        this law's arrays: a compiled caller takes them as one argument
        (:attr:`compiled_tick_parts`)."""
        from fsw.laws import thetad_kernel

        lyap, cyc, mats = self._packed
        n, m = self._a0.shape[0], self._m
        self._block, v = thetad_kernel.pack_block(n, m, self.n_terms, {
            "head": (self._row_substep, self.settings.theta), "theta_pow": self._theta_pow,
            "a0": self._a0, "g0w": self._g0_weight, "q": self._q, "mats": mats,
            "terms": self._terms, "out": self._out, "work": self._work, "a_x": self._a_x,
            "b_x": self._b_x, "t0_work": self._t0_buf})
        self._theta_pow, self._a0, self._g0_weight, self._q = (v["theta_pow"], v["a0"], v["g0w"],
                                                               v["q"])
        self._packed = (lyap, cyc, v["mats"])
        self._terms, self._out, self._work = v["terms"], v["out"], v["work"]
        self._a_x, self._b_x, self._t0_buf = v["a_x"], v["b_x"], v["t0_work"]
        self._contrib = self._out[:self.n_terms, :m]
        self._norms = self._out[:self.n_terms, m]
        self._t0_here, self._t0_work = self._t0_buf[6], self._t0_buf[:6]

    @property
    def compiled_tick_parts(self) -> tuple[tuple[int, ...], tuple[np.ndarray, ...], tuple]:
        """What a compiled caller needs to run :func:`fsw.laws.thetad_kernel.thetad_step_native`
        inside its own call (:mod:`fsw.executive.compiled_tick`): (the integers n, m, n_terms, the addresses
        of the plant's compiled A and B, dt_ns, the guard mode; the arrays: the block of
        :func:`~fsw.laws.thetad_kernel.block_layout`, the plant's context, the T0 rows, the
        Lyapunov factors, the rows' usability and ε, the complex work buffer; the kernels'
        sizes, :func:`~fsw.laws.thetad_kernel.sizes_of`). Only when
        :attr:`compiled_tick_ready`."""
        lyap, cyc, _ = self._packed
        a, b = (int(address) for address in self._sdc)
        return ((self._a0.shape[0], self._m, self.n_terms, a, b, self._dt_ns, self._guard_mode),
                (self._block, self._native.ctx, self._t0_rows, lyap, cyc, self._cwork),
                self._sizes)

    def reset(self) -> None:
        self._held = None
        self._last_good = None

    def step(self, k: int, x: np.ndarray, max_terms: int | None = None,
             feedback: np.ndarray | None = None, s_ns: int | None = None) -> StepResult:
        """θ-D command at cycle ``k`` and state ``x``.

        Parameters
        ----------
        k : int
            Cycle index into the gain table, 0 ≤ k < N.
        x : (n,) array
            Measured state, state units.
        max_terms : int, optional
            Evaluate at most this many terms (an anytime budget); T0 is always evaluated.
        feedback : (n,) array, optional
            The vector the gain multiplies (default ``x``): u = −R⁻¹B(x)ᵀ Σ θⁿTn(x) · feedback,
            e.g. a follower's consensus error (seed eq. 4.7).
        s_ns : int, optional
            Exact grid position of the time-to-go (grid units, 0 … tf_ns): T0 is taken there
            (:meth:`t0_at`); default row k's grid point. The other terms use row k.
        """
        y = x if feedback is None else feedback
        if self._held is not None:                   # "hold" guard latched earlier
            return self._apply_gain(self._held, self.plant.B(x), y, GUARD_HELD)
        hold_gain = self._hold_gain
        if hold_gain and self._last_good is not None and not self._tab["usable"][k]:
            return self._apply_gain(self._last_good, self.plant.B(x), y, GUARD_UNUSABLE_HELD)
        n_req = self.n_terms if max_terms is None else max(1, min(self.n_terms, max_terms))
        if self._summed and (getattr(x, "shape", None) != self._state_shape
                             or getattr(y, "shape", None) != self._state_shape):
            # the compiled kernels read the vectors by the plant's sizes, not by their shapes
            raise ValueError(f"θ-D step: state of shape {np.shape(x)} and feedback of shape "
                             f"{np.shape(y)}; the plant's are {self._state_shape}")
        used, guard = self._series(k, s_ns, x, y, n_req)
        if guard == GUARD_TRUNCATED and self.settings.guard == "hold":
            self._held = self._total_gain(used)
            guard = GUARD_HELD
        elif hold_gain and guard == GUARD_NONE and used == self.n_terms:
            self._last_good = self._total_gain(used)
        if self._summed:                # the kernel's output block
            return self._summed_result(used, guard)
        contributions = self._contrib.copy()
        u = contributions[0].copy()
        for i in range(1, used):
            u += contributions[i]
        return StepResult(u, contributions, used, self._norms.copy(), guard)

    def compiled_command(self) -> np.ndarray:
        """A copy of the command of the compiled step just taken (its output block's sum row):
        what the flight software issues, before it takes the step's time."""
        return self._block_parts[0].copy()

    def compiled_result(self, used: int, code: int, u: np.ndarray | None = None) -> StepResult:
        """The result of the compiled step just taken (``used`` terms, guard ``code``), read
        from its output block; ``u``: the command already copied from it
        (:meth:`compiled_command`), default a new copy."""
        return self._summed_result(used, GUARD_OF_CODE[code], u)

    def _summed_result(self, used: int, guard: str, u: np.ndarray | None = None) -> StepResult:
        """The kernel's output block as a result: copies of its command (or ``u``, one made
        already), shares and norms (views of the block, made once). Built from its fields'
        tuple, as the NamedTuple's ``_make`` builds it but without its length check and the
        Python frame of its ``__new__``, which would be paid inside the step's time: the five
        fields, in :class:`StepResult`'s order."""
        command, shares, norms = self._block_parts
        return _new_tuple(StepResult, (command.copy() if u is None else u, shares.copy(), used,
                                       norms.copy(), guard))

    def t0_at(self, k: int, s_ns: int | None) -> np.ndarray:
        """T0 at grid position ``s_ns``: row k's when None or on a grid point; between rows, the
        Riccati equation carried from the nearest row (:func:`t0_from_row`, RK4 in substeps of
        at most 1/ROW_SUBSTEPS of a row; the compiled twin when ``kernel = "numba"``)."""
        t0 = self._t0_rows
        if s_ns is None:
            return t0[k]
        if s_ns < 0:
            raise ValueError(f"time-to-go position s_ns = {s_ns}: expected 0 ... tf")
        row, rest_ns = t0_origin(s_ns, self._dt_ns, self._cycles)   # the nearest row, tf included
        if rest_ns == 0:
            return t0[row]
        ds, h_max = rest_ns * 1e-9, self._row_substep
        if self.settings.kernel == "numba":
            self._t0_from_row(self._sizes, t0[row], ds, h_max, self._a0, self._g0_weight,
                              self._q, self._t0_here, self._t0_work)
            return self._t0_here
        return t0_from_row(t0[row], ds, h_max, self._a0, self._g0_weight, self._q)

    def _total_gain(self, used: int) -> np.ndarray:
        """Σ θⁿ Tn over the first ``used`` terms of the last evaluation."""
        return np.einsum("i,ijk->jk", self._theta_pow[:used], self._terms[:used])

    def _apply_gain(self, gain: np.ndarray, b: np.ndarray, y: np.ndarray, guard: str) -> StepResult:
        """u = −R⁻¹ B(x)ᵀ gain y, reported as a single contribution."""
        contributions = np.zeros_like(self._contrib)
        contributions[0] = -(self._r_inv @ (b.T @ (gain @ y)))
        return StepResult(contributions[0].copy(), contributions, 1, np.zeros(self.n_terms), guard)

    def _series_native(self, k: int, s_ns: int | None, x: np.ndarray, y: np.ndarray,
                       n_req: int) -> tuple[int, str]:
        """T0 (:meth:`t0_at`'s, compiled) and the compiled series with the plant's compiled A
        and B (:mod:`fsw.native.sdc`), in one call."""
        x_c = np.ascontiguousarray(x, dtype=float)
        y_c = x_c if y is x else np.ascontiguousarray(y, dtype=float)
        if s_ns is None:
            s_ns = k * self._dt_ns                  # row k's grid point: row k's T0
        elif s_ns < 0:
            raise ValueError(f"time-to-go position s_ns = {s_ns}: expected 0 ... tf")
        args = (*self._native_head, k, s_ns, x_c, y_c, *self._native_grid, n_req,
                *self._native_tail)
        # the compiled version's entry point (fsw/native/entry.py), for calls of the types it
        # was made for: every argument is bound at boot or made here (the vectors float64,
        # C-contiguous, of the plant's shape: step checks it), but the three integers, which
        # a caller may hand in as other numbers (a float row would be truncated by the entry
        # point, not refused): those calls go through the dispatcher
        typed = (type(k) in _INTEGERS and type(s_ns) in _INTEGERS
                 and type(n_req) in _INTEGERS)
        entry = self._native_entry
        used, code = (entry if typed and entry is not None else self._kernel)(*args)
        if entry is None and typed:         # the first call of the usual types
            self._native_entry = entry_for(self._kernel, args)
        return used, GUARD_OF_CODE[code]

    def _series_numba(self, k: int, s_ns: int | None, x: np.ndarray, y: np.ndarray,
                      n_req: int) -> tuple[int, str]:
        """The compiled series, T0, A(x) and B(x) taken from here."""
        t0 = self.t0_at(k, s_ns)
        b = self.plant.B(x)
        a_x = self.plant.A(x) if n_req > 1 else self._a0
        lyap, cyc, mats = self._packed
        used, code = self._kernel(self._sizes, k, x, y, a_x, b, t0, lyap, cyc, mats,
                                  self.settings.theta, self._theta_pow, n_req,
                                  self._guard_mode, self._terms, self._out,
                                  self._work, self._cwork)
        return used, GUARD_OF_CODE[code]

    def _measure(self, scaled_term: np.ndarray, contribution: np.ndarray) -> float:
        """The guard's size of a term: ‖its share of u‖₂ ("control") or ‖θⁿTn‖_F ("matrix")."""
        if self._guard_mode == 2:
            return float(np.linalg.norm(contribution))
        return float(np.linalg.norm(scaled_term))

    def _series_numpy(self, k: int, s_ns: int | None, x: np.ndarray, y: np.ndarray,
                      n_req: int) -> tuple[int, str]:
        """Reference evaluation of the series (docs/method.md, term by term)."""
        t0 = self.t0_at(k, s_ns)
        b = self.plant.B(x)
        tab = self._tab
        theta = self.settings.theta
        terms, norms, contributions = self._terms, self._norms, self._contrib
        norms[:] = 0.0
        contributions[:] = 0.0
        rb = self._r_inv @ b.T                       # R⁻¹ B(x)ᵀ, (m, n)
        terms[0] = t0
        contributions[0] = -(rb @ (terms[0] @ y))
        norms[0] = self._measure(terms[0], contributions[0])
        guard = GUARD_NONE
        used = 1
        if n_req > 1 and not tab["usable"][k]:
            guard = GUARD_UNUSABLE
            n_req = 1
        if n_req > 1:
            d_a = (self.plant.A(x) - self._a0) / theta
            d_g = (b - self._g0) / theta
            has_dg = bool(np.any(d_g))
            if has_dg:
                g1 = self._g0r @ d_g.T
                g1 = g1 + g1.T                       # g0 R⁻¹ Δgᵀ + Δg R⁻¹ g0ᵀ
                g2 = d_g @ self._r_inv @ d_g.T
            v, w, mm = tab["lyap_v"][k], tab["lyap_w"][k], tab["lyap_m"][k]
            eps = tab["eps"][k]
            for i in range(1, n_req):
                rhs = series_rhs(terms, i, d_a, self._g0_weight,
                                 g1 if has_dg else None, g2 if has_dg else None)
                terms[i] = lyapunov_solve(v, w, mm, eps[i - 1] * rhs)
                contributions[i] = -(rb @ (self._theta_pow[i] * (terms[i] @ y)))
                norms[i] = self._measure(self._theta_pow[i] * terms[i], contributions[i])
                if self._guard_mode != 0 and not (norms[i] <= norms[i - 1]):
                    contributions[i] = 0.0
                    guard = GUARD_TRUNCATED
                    break
                used = i + 1
        return used, guard


GUARD_OF_CODE = {0: GUARD_NONE, 1: GUARD_TRUNCATED, 2: GUARD_UNUSABLE}
#: the integer types the compiled step's entry point takes as its int64 arguments as they are
#: (numba types both as int64; any other number goes through the dispatcher)
_INTEGERS = (int, np.int64)
_new_tuple = tuple.__new__            # a NamedTuple built from its fields' tuple


#: RK4 substeps per gain row when T0 is carried from a row to the exact time-to-go (so at most
#: ROW_SUBSTEPS // 2 of them: the nearest row is at most half a row away). On the RLV, 4 gives
#: T0 to ≤ 5e-5 relative in the last rows (where it changes by 15–35 % a row) and ≤ 1e-9 before
#: them; 8 gives ≤ 3e-6 for twice the substeps a cycle.
ROW_SUBSTEPS = 4


def dre_slope(p: np.ndarray, a0: np.ndarray, g0_weight: np.ndarray, q: np.ndarray) -> np.ndarray:
    """dT0/ds = −(P A0 + A0ᵀ P − P G0 P + Q): the design's Riccati equation (seed 2.19), s the
    schedule variable (s, or the RLV's ft)."""
    return -(p @ a0 + a0.T @ p - p @ g0_weight @ p + q)


def t0_from_row(p: np.ndarray, ds: float, h_max: float, a0: np.ndarray, g0_weight: np.ndarray,
                q: np.ndarray) -> np.ndarray:
    """T0 a distance ``ds`` (schedule units, either sign) from a grid row where it is ``p``: the
    Riccati equation integrated by classical RK4 in ceil(|ds| / h_max) equal substeps (reference
    path; :func:`fsw.laws.thetad_kernel.t0_from_row`)."""
    steps = max(1, int(np.ceil(abs(ds) / h_max)))
    h = ds / steps
    for _ in range(steps):
        k1 = dre_slope(p, a0, g0_weight, q)
        k2 = dre_slope(p + 0.5 * h * k1, a0, g0_weight, q)
        k3 = dre_slope(p + 0.5 * h * k2, a0, g0_weight, q)
        k4 = dre_slope(p + h * k3, a0, g0_weight, q)
        p = p + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return p


def series_rhs(terms: np.ndarray, i: int, d_a: np.ndarray, g0_weight: np.ndarray,
               g1: np.ndarray | None, g2: np.ndarray | None) -> np.ndarray:
    """Right-hand side C of term i's Lyapunov equation Ti Acl + Aclᵀ Ti = εi C (docs/method.md):
    −(Ti−1 ΔA + ΔAᵀ Ti−1) + Σ Tj G0 Ti−j, plus the G1, G2 sums when Δg ≠ 0 (``g1``, ``g2`` not
    None). Works on single matrices (n, n) and on batches (K, n, n) alike."""
    prev = terms[i - 1]
    rhs = -(prev @ d_a + np.swapaxes(d_a, -1, -2) @ prev)
    for j in range(1, i):
        rhs += terms[j] @ g0_weight @ terms[i - j]
    if g1 is not None:
        for j in range(i):
            rhs += terms[j] @ g1 @ terms[i - 1 - j]
        for j in range(i - 1):
            rhs += terms[j] @ g2 @ terms[i - 2 - j]
    return rhs
