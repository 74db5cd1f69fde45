"""The flight executive's tick in one compiled call, up to the command being ready (the same
work as the groups' tasks of :class:`fsw.executive.flight_executive.FlightExecutive`, the same bits).

For a θ-D flight software whose law steps in one compiled call with the plant's compiled A and
B (:attr:`fsw.executive.flight_software.FlightSoftware.compiled_tick_ready`), one call here does what the
executive's tick does before the command is ready, with the decision rules of
:mod:`fsw.executive.rules` compiled from their one source: the frame's gain row
(:func:`~fsw.executive.rules.grid_position`), its classification (:func:`~fsw.executive.rules.frame_code`), the
count of consecutive unusable frames, the mode logic when the mode group is due
(:func:`~fsw.executive.rules.mode_transition`) and, in ``active`` mode on a usable frame, the budget's
plan (:func:`~fsw.executive.rules.planned_terms`), the law's compiled step and the check that its
command is finite (for a plant with a compiled prepare, :class:`fsw.native.sdc.NativePrepare`,
that prepare first and its feed-forward added to the command). The call keeps no state of the
executive's: the executive hands in the modes' and the flight software's state and writes back
what it gets, then records the cycle with the same Python code as its readable path (the
budget, the certificate, the command limit, the records, the telemetry group). It writes, in
place, the law's buffers and, for a plant with a compiled prepare, the plant's context and the
prepare's output, which the plant adopts.

Codes: frame events, modes and mode-change reasons are :mod:`fsw.executive.rules`' codes.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fsw.executive import modes
from fsw.native.bound_arrays import BoundArrays, complex_view, float_view
from fsw.executive.budget import CycleBudget
from fsw.capabilities import Mirrors
from fsw.interfaces import SensorFrame
from fsw.laws.thetad import ThetaDLaw
from fsw.laws.thetad_kernel import GUARD_CODE_NONE, block_views, thetad_step_native
from fsw.executive.rules import (FRAME_USABLE, MODE_ACTIVE, frame_code_native, grid_position_native,
                       mode_transition_native, planned_terms_native)
from fsw.native.entry import entry_for
from fsw.native.sdc import call_prepare

_NO_BUDGET = (0, 0, 0, 1.0, False)   # the plan's arguments without a budget: every term
#: what the compiled tick computes in place of Python methods (fsw/capabilities.py): the law's
#: step, and the budget's plan (a budget that plans otherwise sends its ticks to the readable
#: path)
LAW_STEP = Mirrors(ThetaDLaw, ("step",), "the compiled tick")
BUDGET_PLAN = Mirrors(CycleBudget, ("plan_terms",), "the compiled tick")
_contiguous, _F64 = np.ascontiguousarray, np.dtype(np.float64)        # (looked up once)


@njit(cache=True, fastmath=False)
def _all_finite(x):
    """Whether every value of ``x`` is finite."""
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


#: the compiled tick's fixed integers (``fixed``): the law's (n, m, n_terms, the addresses of the
#: plant's compiled A and B, dt_ns, the guard mode) then the executive's, then the address,
#: size and last dimension of each of the :data:`BOUND` arrays
#: (:class:`fsw.native.bound_arrays.BoundArrays`)
FIXED = ("n", "m", "n_terms", "sdc_a", "sdc_b", "dt_ns", "guard_mode", "last_row", "tf_ns",
         "exact_togo", "modes_tf_ns", "safe_after_invalid", "prepare")
#: the arrays the compiled tick reads by address, in ``fixed``'s order after :data:`FIXED`: the
#: law's (:attr:`fsw.laws.thetad.ThetaDLaw.compiled_tick_parts`: its block, the plant's context,
#: the T0 rows, the Lyapunov factors, the rows' usability and ε, the complex work buffer), then
#: the compiled prepare's constants and output (:class:`fsw.native.sdc.NativePrepare`)
BOUND = ("block", "ctx", "t0_rows", "lyap", "cyc", "cwork", "prep_params", "prepared")
#: their dtypes (their shapes: :func:`_check_bound`; ``cyc`` has a column for each of the
#: table's terms, which the law may use fewer of, so its view takes its own last dimension)
_BOUND_DTYPES = (np.float64, np.float64, np.float64, np.complex128, np.float64, np.complex128,
                 np.float64, np.float64)
#: where each :data:`FIXED` integer is in ``fixed`` (module constants: numba folds them)
_N_TERMS, _SDC_A, _SDC_B, _DT_NS, _GUARD_MODE, _LAST_ROW, _TF_NS, _EXACT_TOGO, _MODES_TF_NS, \
    _SAFE_AFTER_INVALID, _PREPARE = (FIXED.index(name) for name in (
        "n_terms", "sdc_a", "sdc_b", "dt_ns", "guard_mode", "last_row", "tf_ns", "exact_togo",
        "modes_tf_ns", "safe_after_invalid", "prepare"))


def _words_of(name: str) -> int:
    """Where the :data:`BOUND` array ``name``'s three words start in ``fixed``."""
    return len(FIXED) + 3 * BOUND.index(name)


#: where each :data:`BOUND` array's words start in ``fixed``: its address, then its size, then
#: its last dimension (:data:`_ADDRESS`, :data:`_SIZE`, :data:`_LAST_DIM` added)
_BLOCK, _CTX, _T0_ROWS, _LYAP, _CYC, _CWORK, _PREP_PARAMS, _PREPARED = (
    _words_of(name) for name in ("block", "ctx", "t0_rows", "lyap", "cyc", "cwork",
                                 "prep_params", "prepared"))
_ADDRESS, _SIZE, _LAST_DIM = 0, 1, 2


@njit(cache=True, fastmath=False)
def _float_at(fixed, at):
    """The float64 :data:`BOUND` array whose words start at ``fixed[at]``, flat."""
    return float_view(fixed[at + _ADDRESS], fixed[at + _SIZE])


@njit(cache=True, fastmath=False)
def _complex_at(fixed, at):
    """The complex128 :data:`BOUND` array whose words start at ``fixed[at]``, flat."""
    return complex_view(fixed[at + _ADDRESS], fixed[at + _SIZE])


@njit(cache=True, fastmath=False)
def _bound_views(fixed, n):
    """The :data:`BOUND` arrays in their shapes (:func:`_check_bound`), viewed at their
    addresses in ``fixed``."""
    block, ctx = _float_at(fixed, _BLOCK), _float_at(fixed, _CTX)
    t0_rows = _float_at(fixed, _T0_ROWS).reshape((fixed[_T0_ROWS + _SIZE] // (n * n), n, n))
    lyap = _complex_at(fixed, _LYAP).reshape((fixed[_LYAP + _SIZE] // (3 * n * n), 3, n, n))
    columns = fixed[_CYC + _LAST_DIM]
    cyc = _float_at(fixed, _CYC).reshape((fixed[_CYC + _SIZE] // columns, columns))
    cwork = _complex_at(fixed, _CWORK).reshape((2, n, n))
    prep_params, prepared = _float_at(fixed, _PREP_PARAMS), _float_at(fixed, _PREPARED)
    return block, ctx, t0_rows, lyap, cyc, cwork, prep_params, prepared


def _check_bound(arrays: tuple[np.ndarray, ...], n: int) -> None:
    """Refuse, by name, a :data:`BOUND` array whose shape its view in :func:`_bound_views`
    would not give back (the views are made by n and by the sizes alone)."""
    block, _, t0_rows, lyap, cyc, cwork, _, _ = arrays
    expected = {"block": block.ndim == 1, "t0_rows": t0_rows.shape[1:] == (n, n),
                "lyap": lyap.shape[1:] == (3, n, n), "cyc": cyc.ndim == 2,
                "cwork": cwork.shape == (2, n, n)}
    for name, fits in expected.items():
        if not fits:
            shape = arrays[BOUND.index(name)].shape
            raise ValueError(f"compiled tick: bound array '{name}' of shape {shape} does not "
                             f"fit n = {n}")


@njit(cache=True, fastmath=False)
def flight_tick(t_ns, schedule, has_schedule, valid, x, y, has_y, last_ns, has_last,
                invalid_streak, mode, run_modes, budget_ns, base_ns, per_term_ns, inflation,
                anytime, fixed, sizes):
    """One tick up to the command (module docstring). ``x``: the frame's measured values;
    ``y``: what the gain multiplies when ``has_y`` (a consensus error), else the model state
    (``x``, or the plant's compiled preparation of it); ``budget_ns`` .. ``anytime``: the
    budget's plan (:func:`fsw.executive.rules.planned_terms`; ``per_term_ns`` 0: every term); ``fixed``: the
    integers :data:`FIXED` (``prepare``: the address of the plant's compiled prepare, 0:
    none), then the address, size and last dimension of each :data:`BOUND` array (the law's;
    the compiled prepare's constants and output: the model state, then the feed-forward the
    command gets), which it views there (:func:`_bound_views`); ``sizes``: the kernels' n and m
    (:func:`fsw.laws.thetad_kernel.sizes_of`: the loop bounds of this version; ``fixed``
    holds the same n and m).
    Returns (frame event, invalid streak, mode, reason, gain row, terms planned, terms used,
    guard code, command finite), by :mod:`fsw.executive.rules`' codes."""
    n, m, n_t, dt_ns = len(sizes[0]), len(sizes[1]), fixed[_N_TERMS], fixed[_DT_NS]
    guard_mode, last_row, tf_ns = fixed[_GUARD_MODE], fixed[_LAST_ROW], fixed[_TF_NS]
    exact_togo, modes_tf_ns, safe_after = (fixed[_EXACT_TOGO], fixed[_MODES_TF_NS],
                                           fixed[_SAFE_AFTER_INVALID])
    prepare = fixed[_PREPARE]
    k, s_ns = grid_position_native(t_ns, schedule, has_schedule, dt_ns, last_row, tf_ns)
    finite = _all_finite(x) and (not has_schedule or np.isfinite(schedule))
    event = frame_code_native(valid, finite, t_ns, last_ns, has_last)
    invalid_streak = 0 if event == FRAME_USABLE else invalid_streak + 1
    reason = 0
    if run_modes:
        mode, reason = mode_transition_native(mode, t_ns, modes_tf_ns, event == FRAME_USABLE,
                                              invalid_streak, safe_after)
    planned, used, code, finite = 0, 0, GUARD_CODE_NONE, True
    if mode == MODE_ACTIVE and event == FRAME_USABLE:
        planned = planned_terms_native(n_t, budget_ns, base_ns, per_term_ns, inflation, anytime)
        n_req = planned if planned > 1 else 1
        if exact_togo == 0:
            s_ns = k * dt_ns
        block, ctx, t0_rows, lyap, cyc, cwork, prep_params, prepared = _bound_views(fixed, n)
        a0, g0w, q, mats, terms, work, a_x, t0_work, head, theta_pow, out, b_x = block_views(
            block, n, m, n_t)
        state = x
        if prepare != 0:                         # the plant's compiled prepare: e, u_ff
            call_prepare(prepare, x, t_ns * 1e-9, prep_params, ctx, prepared)
            state = prepared[:n]
        used, code = thetad_step_native(sizes, fixed[_SDC_A:_SDC_B + 1], ctx, k, s_ns, state,
                                        y if has_y else state, t0_rows, dt_ns, head[0], a0, g0w,
                                        q, lyap, cyc, mats, head[1], theta_pow, n_req,
                                        guard_mode, terms, out, work, cwork, a_x, b_x, t0_work)
        if prepare != 0:                         # u = Σ contributions + feed-forward
            for j in range(m):
                out[n_t, j] = out[n_t, j] + prepared[n + j]
        for j in range(m):
            finite = finite and np.isfinite(out[n_t, j])
    return event, invalid_streak, mode, reason, k, planned, used, code, finite


class CompiledTick:
    """The executive's compiled tick, bound to one executive's flight software (build it with
    :meth:`of`, which says whether it serves)."""

    def __init__(self, executive) -> None:
        fsw = executive.fsw
        self._fsw, self._modes = fsw, executive.modes
        law_fixed, arrays, sizes = fsw.law.compiled_tick_parts
        prep = fsw.native_prepare
        #: the compiled prepare's output (None: no prepare)
        self.prepared = None if prep is None else np.zeros(prep.out_size)
        self._measured = fsw.plant.n if prep is None else prep.measured
        #: the shapes the kernels read: the frame's vector, a gain vector handed in (feedback)
        self._x_shape, self._y_shape = (self._measured,), (fsw.plant.n,)
        prep_arrays = ((np.zeros(1), np.zeros(1)) if prep is None
                       else (np.ascontiguousarray(prep.params, dtype=float), self.prepared))
        #: the arrays the call reads by address, kept alive here for the tick's life
        _check_bound((*arrays, *prep_arrays), fsw.plant.n)
        self.bound = BoundArrays(tuple(zip(BOUND, (*arrays, *prep_arrays), _BOUND_DTYPES)))
        fixed = np.array((*law_fixed, fsw._last_row, fsw._tf_ns, int(fsw._exact_togo),
                          executive.modes.tf_ns, executive.modes.safe_after_invalid,
                          0 if prep is None else prep.address, *self.bound.words),
                         dtype=np.int64)
        # the call's last arguments, bound once
        self._last_args = (fixed, sizes)
        self._mode_divisor = executive.scheduler.group("modes").divisor
        self._budget, self._budget_planned = None, True
        #: the compiled version's entry point, taken at the first call (fsw/native/entry.py)
        self._entry = None
        self._warm_up(np.asarray(fsw.plant.defaults.get("x0", ()), float))

    @classmethod
    def of(cls, executive) -> "tuple[CompiledTick | None, str | None]":
        """The compiled tick of ``executive`` and None, or None and why it does not serve: a
        flight software that says it may not take it (``compiled_tick_reason``) or a law
        whose ``step`` is not the θ-D law's own (:data:`LAW_STEP`). (The executive asks only
        when its tasks are its class's own.)"""
        fsw = executive.fsw
        why = fsw.compiled_tick_reason or LAW_STEP.why_not(fsw.law)
        return (None, why) if why is not None else (cls(executive), None)

    def _warm_up(self, x: np.ndarray) -> None:
        """One call at boot on an invalid frame (the first call of a compiled function loads it
        from numba's cache, milliseconds): nothing is written back."""
        x = x if x.shape == (self._measured,) else np.ones(self._measured)
        self(SensorFrame(0, x, False), None, 1)

    def __call__(self, frame: SensorFrame, feedback: np.ndarray | None, tick: int):
        """The compiled part of tick ``tick`` on ``frame``: :func:`flight_tick`'s result as it
        returns it, by codes (frame event, invalid streak, mode, reason
        code, gain row, terms planned, terms used, guard code, command finite: the executive
        turns the codes it needs into names, after the step's time), or None (nothing done)
        when the frame's vector or ``feedback`` is not of the plant's shape, or the budget
        plans its own way (a subclass overriding
        ``plan_terms``)."""
        fsw, mode_logic, budget = self._fsw, self._modes, self._fsw.budget
        if budget is not self._budget:      # a budget set since: is its plan the compiled one's?
            self._budget = budget
            self._budget_planned = budget is None or BUDGET_PLAN.why_not(budget) is None
        if not self._budget_planned:
            return None
        # the kernels read the vectors by the plant's sizes: a vector of another shape (or
        # dimension: the entry point below would read it as memory) goes to the readable tick
        x = _contiguous(frame.x, _F64)
        if x.shape != self._x_shape:
            return None
        has_y = feedback is not None
        y = _contiguous(feedback, _F64) if has_y else x
        if has_y and y.shape != self._y_shape:
            return None
        t_ns, last, schedule = frame.t_ns, fsw._last_frame_ns, frame.schedule
        plan = (_NO_BUDGET if budget is None else
                (budget.budget_ns, budget.base_ns, budget.per_term_ns, budget.inflation,
                 budget.overrun == "anytime"))
        # the compiled version's entry point (fsw/native/entry.py) converts its arguments
        # without asking, so it takes only calls whose types are the ones it was made for:
        # every type is made here or bound once, but the frame's time (an int; the last one
        # is kept as int(t_ns)), the budget's (ns ints and a float inflation: CycleBudget
        # checks them when built, but they may be set since) and the modes' own; any other
        # call goes through the dispatcher
        typed = type(t_ns) is int and (
            budget is None or (type(plan[0]) is int and type(plan[1]) is int
                               and type(plan[2]) is int and type(plan[3]) is float))
        entry = self._entry
        call = entry if typed and entry is not None else flight_tick
        args = (t_ns, 0.0 if schedule is None else float(schedule), schedule is not None,
                bool(frame.valid), x, y, has_y, 0 if last is None else last, last is not None,
                mode_logic.invalid_streak, modes.CODES[mode_logic.mode],
                tick % self._mode_divisor == 0, *plan, *self._last_args)
        placed = call(*args)
        if entry is None and typed:         # the first call of the usual types
            self._entry = entry_for(flight_tick, args)
        return placed
