"""The executive's compiled tick (fsw/executive/compiled_tick.py): the twin of its groups' tasks up to the
command, the same bits, events and mode changes as the readable tick, and out of the way when
the scheduler's tasks are no longer the executive's own."""

from __future__ import annotations

import numpy as np
import pytest

from config.assembly import build_executive
from config.plan import plan_of
from config.scenario import load_scenario
from fsw.executive import compiled_tick, modes
from fsw.executive.budget import CycleBudget
from fsw.interfaces import SensorFrame
from sim.engine.run import design_for


def build_executive_of(scenario, table):
    """The executive of ``scenario``'s run on ``table``."""
    return build_executive(plan_of(scenario), table)


@pytest.fixture(scope="module")
def designed():
    return {name: (load_scenario(name, {}), design_for(load_scenario(name, {})))
            for name in ("benchmark2d", "rlv", "consensus")}


def _executive(designed, name, compiled, **sets):
    sc, table = designed[name]
    ex = build_executive_of(load_scenario(name, sets) if sets else sc, table)
    assert ex.tick_path == "numba"
    if not compiled:                    # the readable path: grid_of, law.step
        ex._compiled = None
        assert ex.tick_path == "numpy"
    return ex


def test_the_compiled_tick_serves_where_the_law_and_the_plant_allow(designed):
    sc, table = designed["benchmark2d"]
    for sets, reason in (({}, None), ({"guard": "hold"}, "guard 'hold'"),
                         ({"sdc_kernel": "numpy"}, "not one compiled call"),
                         ({"model_kernel": "numpy"}, "not one compiled call"),
                         ({"controller": "fsdre"}, "FsdreLaw has no compiled step")):
        ex = build_executive_of(load_scenario("benchmark2d", sets), table)
        assert ex.tick_path == ("numba" if reason is None else "numpy"), sets
        assert (ex.tick_reason is None) if reason is None else (reason in ex.tick_reason), sets
    j2 = load_scenario("j2formation", {"horizon": "", "tf": 100.0})
    ex = build_executive_of(j2, design_for(j2))           # its prepare has a compiled twin
    assert ex.tick_path == "numba" and ex.fsw.native_prepare is not None


def _fly(ex, name, x0, rng):
    """A hard sequence of frames: noise, NaN states, invalid flags in streaks (to SAFE and
    back), stale and repeated times, an anytime budget that plans 1, 2 or all terms by its
    prediction (never measured over: no slip, no timing-dependent inflation), and frames past
    the horizon (COMPLETE)."""
    period = ex.scheduler.base_tick_ns
    ex.fsw.budget = CycleBudget(10**9, "anytime", base_ns=10**8, per_term_ns=10**8)
    tf_ns = ex.modes.tf_ns
    cycles = 420
    for i in range(cycles):
        x = x0 * (1.0 + 0.05 * rng.standard_normal(x0.shape[0]))
        if i % 41 == 9:
            x[-1] = np.nan
        valid = not (100 <= i < 114 or i % 31 == 4)            # a streak of 14: SAFE
        t = i * period
        if name != "rlv" and i > cycles - 24:
            t = tf_ns + (i - cycles + 18) * period              # up to and past the horizon
        if i % 47 == 7:
            t -= period                                          # stale
        schedule = None if name != "rlv" else float(i * 5.3 + rng.uniform(0, 1))
        ex.fsw.budget.budget_ns = (15, 25, 100)[i % 3] * 10**7    # plans 1, 2, all terms
        ex.tick(SensorFrame(t, x, valid, schedule))
    return ex


@pytest.mark.parametrize("name, sets", [("benchmark2d", {}), ("rlv", {}),
                                        ("benchmark2d", {"mode_rate": 100.0,
                                                         "telemetry_rate": 50.0})])
def test_the_compiled_tick_is_the_readable_tick_to_the_bit(designed, name, sets):
    sc = designed[name][0]
    x0 = np.asarray(sc.plant.defaults["x0"], float)
    runs = [_fly(_executive(designed, name, compiled, **sets), name, x0,
                 np.random.default_rng(9)) for compiled in (True, False)]
    fast, slow = runs
    for column in ("u", "contributions", "term_norms", "gain_cycle", "terms_used",
                   "terms_planned", "cycle"):
        assert np.asarray(fast.records.column(column)).tobytes() == \
            np.asarray(slow.records.column(column)).tobytes(), column
    for column in ("event", "guard"):
        assert list(fast.records.column(column)) == list(slow.records.column(column)), column
    assert fast.modes.changes == slow.modes.changes
    assert [(c.old, c.new) for c in fast.modes.changes][:3] == [
        ("boot", "active"), ("active", "safe"), ("safe", "active")]
    assert [(e.cycle, e.kind, e.detail) for e in fast.fsw.budget.events] == \
        [(e.cycle, e.kind, e.detail) for e in slow.fsw.budget.events]
    def counters(ex):                         # the telemetry group's samples, timings left out
        return [(s.cycle, s.t_ns, s.mode, s.cycles, s.slips, s.degraded_cycles)
                for s in ex.telemetry]

    assert counters(fast) == counters(slow) and len(counters(fast)) > 5
    assert (fast.scheduler.tick, fast.fsw._last_frame_ns) == (slow.scheduler.tick,
                                                             slow.fsw._last_frame_ns)
    events = set(fast.records.column("event"))
    assert {"none", "invalid_input", "stale_input", "mode_command"} <= events
    if name != "rlv":
        assert fast.modes.mode == "complete"


def test_a_compiled_command_is_its_own_array_and_the_records(designed):
    """The compiled tick takes the step's time once the command is copied out of the law's
    block and copies the step's shares after: each command stays as issued while later ticks
    write the block, and the record holds that command, with shares that sum to it."""
    ex = _executive(designed, "benchmark2d", True)
    period = ex.scheduler.base_tick_ns
    issued = []
    for i in range(6):
        command = ex.tick(SensorFrame(i * period, np.array([0.3, -0.2]) * (1 + 0.1 * i)))
        record = ex.last_record
        assert record.event == "none" and record.step.u is command.u
        assert not np.shares_memory(command.u, ex.fsw.law._block)
        assert not np.shares_memory(record.step.contributions, ex.fsw.law._block)
        assert np.allclose(record.step.contributions[:record.step.terms_used].sum(axis=0),
                           command.u, rtol=1e-12, atol=0.0)
        issued.append((command.u, command.u.copy(), record.step.contributions,
                       record.step.contributions.copy()))
    assert len({u.tobytes() for _, u, _, _ in issued}) == 6
    for u, kept, shares, kept_shares in issued:
        assert u.tobytes() == kept.tobytes() and shares.tobytes() == kept_shares.tobytes()


def test_the_compiled_steps_time_ends_at_the_commands_copy(designed, monkeypatch):
    """The step's time is taken once the command is copied out of the block: work in that
    copy is in it, the record's copies of the shares and norms after it are not (50 ms of
    spinning in one or the other, against a step of microseconds)."""
    import time

    from fsw.laws.thetad import ThetaDLaw

    def spin(method):
        def slow(self, *args):
            end = time.perf_counter_ns() + 50_000_000
            while time.perf_counter_ns() < end:
                pass
            return method(self, *args)
        return slow

    ex = _executive(designed, "benchmark2d", True)
    period = ex.scheduler.base_tick_ns
    x = np.array([0.3, -0.2])
    ex.tick(SensorFrame(0, x))
    monkeypatch.setattr(ThetaDLaw, "compiled_result", spin(ThetaDLaw.compiled_result))
    ex.tick(SensorFrame(period, x))
    assert ex.last_record.event == "none" and ex.last_record.step_ns < 50_000_000
    monkeypatch.undo()
    monkeypatch.setattr(ThetaDLaw, "compiled_command", spin(ThetaDLaw.compiled_command))
    ex.tick(SensorFrame(2 * period, x))
    assert ex.last_record.step_ns >= 50_000_000


def test_the_mode_logics_bookkeeping_comes_after_the_compiled_steps_time(designed,
                                                                          monkeypatch):
    """The mode change the compiled call decided (boot to active on the first valid frame) is
    written back to the mode manager after the step's time is taken: 50 ms of spinning in it
    are not in the step, and the change is still recorded, with the law's command issued."""
    import time

    from fsw.executive.modes import ModeManager

    change_to = ModeManager.change_to

    def slow(self, *args):
        end = time.perf_counter_ns() + 50_000_000
        while time.perf_counter_ns() < end:
            pass
        return change_to(self, *args)

    ex = _executive(designed, "benchmark2d", True)
    monkeypatch.setattr(ModeManager, "change_to", slow)
    t0 = time.perf_counter_ns()
    command = ex.tick(SensorFrame(0, np.array([0.3, -0.2])))
    assert time.perf_counter_ns() - t0 >= 50_000_000          # the spinning ran in the tick
    assert ex.last_record.event == "none" and ex.last_record.step_ns < 50_000_000
    assert ex.modes.mode == "active" and [c.new for c in ex.modes.changes] == ["active"]
    assert np.any(command.u != 0.0)


@pytest.mark.parametrize("n_terms", [2, 3])
def test_a_law_of_fewer_terms_than_its_table_ticks_to_the_readable_bits(n_terms):
    """A table designed with four terms (D terms on: ε and usability per term) flown with
    fewer: the compiled tick reads the table's per-row columns by the table's own count."""
    sets = {"n_terms": 4, "d_terms": True, "d_k": 0.5}
    table = design_for(load_scenario("benchmark2d", sets))
    assert table.arrays["eps"].shape[1] == 3 and len(set(table.arrays["eps"].ravel())) > 1
    runs = []
    for compiled in (True, False):
        ex = build_executive_of(load_scenario("benchmark2d", {**sets, "n_terms": n_terms}), table)
        assert ex.tick_path == "numba"
        if not compiled:
            ex._compiled = None
        period = ex.scheduler.base_tick_ns
        for i in range(60):
            ex.tick(SensorFrame(i * period, np.array([0.9, -0.7]) * (1 - 0.01 * i)))
        runs.append(ex)
    fast, slow = runs
    assert set(fast.records.column("event")) == {"none"}
    for column in ("u", "contributions", "term_norms", "terms_used"):
        assert np.asarray(fast.records.column(column)).tobytes() == \
            np.asarray(slow.records.column(column)).tobytes(), column


def test_a_consensus_follower_takes_the_compiled_tick_with_the_same_bits(tmp_path):
    from fsw.gains import table as gain_table
    from sim.engine.formation_run import run_consensus

    sc = load_scenario("consensus", {"tf": 2.0})
    gain_table.save(design_for(sc), tmp_path / "g.npz")
    runs = []
    for compiled in (True, False):
        import fsw.executive.compiled_tick as tn
        original = tn.CompiledTick.of
        if not compiled:
            tn.CompiledTick.of = classmethod(lambda cls, ex: (None, "test"))
        try:
            runs.append(run_consensus(load_scenario("consensus", {"tf": 2.0}), tmp_path / "g.npz",
                                      design=False, outputs={}))
        finally:
            tn.CompiledTick.of = original
    fast, slow = runs
    for a, b in zip(fast.records, slow.records):
        assert np.asarray(a.column("u")).tobytes() == np.asarray(b.column("u")).tobytes()


def test_a_task_added_to_a_group_sends_the_ticks_to_the_readable_path(designed):
    ex = _executive(designed, "benchmark2d", True)
    seen = []
    ex.scheduler.group("telemetry").add("extra", lambda tick, t_ns: seen.append(tick))
    assert ex.tick_path == "numpy"
    for k in range(3):
        ex.tick(SensorFrame(k * ex.scheduler.base_tick_ns, np.array([0.3, -0.2])))
    assert seen == [0, 1, 2] and len(ex.records) == 3


@pytest.mark.parametrize("compiled", [True, False])
def test_a_frame_with_a_schedule_value_not_finite_is_invalid_input(designed, compiled):
    """A NaN or infinite schedule value (the RLV's downrange): no gain row can be trusted, so
    the frame is invalid input on both paths (the command held, the invalid streak counted),
    and the flight software's last usable frame is still the one before: the next frame is not
    stale because of it. (It used to raise ValueError from deep in the readable tick.)"""
    ex = _executive(designed, "rlv", compiled)
    x = np.asarray(designed["rlv"][0].plant.defaults["x0"], float)
    ex.tick(SensorFrame(0, x, True, 1.0))
    u = ex.last_record.step.u.copy()
    for i, bad in enumerate((float("nan"), float("inf"), -float("inf")), start=1):
        ex.tick(SensorFrame(i * 20_000_000, x, True, bad))
        assert ex.last_record.event == "invalid_input", bad
        assert np.array_equal(ex.last_record.step.u, u)
        assert ex.modes.invalid_streak == i and ex.fsw._last_frame_ns == 0
    ex.tick(SensorFrame(80_000_000, x, True, 2.0))
    assert ex.last_record.event == "none" and ex.modes.mode == "active"
    assert ex.modes.invalid_streak == 0


def test_the_tick_calls_its_compiled_entry_point_only_with_the_types_it_was_warmed_with(
        designed):
    """After the warm-up the tick calls the compiled version's entry point (no dispatcher
    search, fsw/native/entry.py); frame times of another type (numpy's int64) go through the
    dispatcher, to the same bits, and a frame whose vector is not 1-D is left to the readable
    tick before any compiled call (the entry point would read it as memory)."""
    ex = _executive(designed, "benchmark2d", True)
    tick = ex._compiled
    assert tick._entry is not compiled_tick.flight_tick
    assert tick._entry in [c.entry_point for c in compiled_tick.flight_tick.overloads.values()]
    x0 = np.asarray(designed["benchmark2d"][0].plant.defaults["x0"], float)
    period = ex.scheduler.base_tick_ns
    original = compiled_tick.flight_tick
    runs = []
    for as_time in (int, np.int64):
        fly, calls = _executive(designed, "benchmark2d", True), []
        entry = fly._compiled._entry
        fly._compiled._entry = lambda *a, e=entry: calls.append("entry") or e(*a)
        try:
            compiled_tick.flight_tick = lambda *a: calls.append("dispatcher") or original(*a)
            for i in range(30):
                fly.tick(SensorFrame(as_time(i * period), x0 * (1 + 0.01 * i), True))
        finally:
            compiled_tick.flight_tick = original
        runs.append((fly, calls))
    (by_entry, entry_calls), (by_dispatch, dispatch_calls) = runs
    assert entry_calls == ["entry"] * 30 and dispatch_calls == ["dispatcher"] * 30
    for column in ("u", "contributions", "gain_cycle", "terms_used"):
        assert np.asarray(by_entry.records.column(column)).tobytes() == \
            np.asarray(by_dispatch.records.column(column)).tobytes(), column
    before = (ex.modes.mode, ex.modes.invalid_streak, ex.fsw._last_frame_ns)
    for x, feedback in ((x0.reshape(1, -1), None), (x0, x0.reshape(1, -1)), (x0[:-1], None),
                        (x0, x0[:-1]), (np.append(x0, 1.0), None)):
        assert tick(SensorFrame(0, x, True), feedback, 1) is None      # the readable tick's
    assert (ex.modes.mode, ex.modes.invalid_streak, ex.fsw._last_frame_ns) == before


def test_a_budget_whose_numbers_are_set_to_floats_goes_through_the_dispatcher(designed):
    """CycleBudget checks its numbers when it is built; set to floats since, they would be
    truncated by the entry point (0.5 ns a term → 0, every term planned): such calls go
    through the dispatcher and plan what the readable budget plans."""
    x0 = np.asarray(designed["benchmark2d"][0].plant.defaults["x0"], float)
    period = 10**7
    original = compiled_tick.flight_tick
    planned, calls = [], []
    for compiled in (True, False):
        ex = _executive(designed, "benchmark2d", compiled)
        ex.fsw.budget = CycleBudget(10**9, "anytime", base_ns=10**8, per_term_ns=10**8)
        if compiled:
            entry = ex._compiled._entry
            ex._compiled._entry = lambda *a, e=entry: calls.append("entry") or e(*a)
        try:
            compiled_tick.flight_tick = lambda *a: calls.append("dispatcher") or original(*a)
            for i in range(6):
                if i == 3:    # room 10⁸ + 0.5 ns, a term 10⁸ + 0.7 ns: 1 term (truncated: 2)
                    ex.fsw.budget.budget_ns = 200_000_000.5
                    ex.fsw.budget.per_term_ns = 100_000_000.7
                ex.tick(SensorFrame(i * period, x0 * (1 + 0.01 * i), True))
        finally:
            compiled_tick.flight_tick = original
        planned.append(list(ex.records.column("terms_planned")))
    assert calls == ["entry"] * 3 + ["dispatcher"] * 3
    assert planned[0] == planned[1] and planned[0][3:] == [1, 1, 1]


def test_what_the_compiled_tick_is_not_the_twin_of_takes_the_readable_tick(designed):
    """A budget whose plan is its own, an executive whose tasks are its own, a law whose step is
    its own: the readable tick runs them (the compiled one would skip them)."""
    from fsw.executive.flight_executive import FlightExecutive
    from fsw.laws.thetad import ThetaDLaw

    class Generous(CycleBudget):
        plans = 0

        def plan_terms(self, n_terms):
            Generous.plans += 1
            return n_terms

    ex = _executive(designed, "benchmark2d", True)
    ex.fsw.budget = Generous(10**9)
    for k in range(3):
        ex.tick(SensorFrame(k * ex.scheduler.base_tick_ns, np.array([0.3, -0.2])))
    assert Generous.plans == 3                   # its plan asked each cycle (compiled: never)

    class Logging(FlightExecutive):
        def _modes_task(self, tick, t_ns):
            super()._modes_task(tick, t_ns)

    logging = Logging(ex.fsw)
    assert logging.tick_path == "numpy"
    assert logging.tick_reason == ("Logging._modes_task is not FlightExecutive._modes_task, "
                                   "which the compiled tick mirrors")

    class Stepping(ThetaDLaw):
        def step(self, *args, **kwargs):
            return super().step(*args, **kwargs)

    fsw = ex.fsw
    fsw.law = Stepping(fsw.plant, fsw.table, fsw.law.settings)
    stepping = FlightExecutive(fsw)
    assert compiled_tick.CompiledTick.of(stepping)[0] is None
    assert stepping.tick_path == "numpy" and "Stepping.step is not ThetaDLaw.step" in \
        stepping.tick_reason


@pytest.mark.parametrize("compiled", [True, False])
def test_a_command_that_overflows_is_held_on_either_path(designed, compiled):
    """x = 1e308 on the 2-D benchmark (T0 x is inf): the compiled tick and the readable path
    each find the command not finite, and the last one is held."""
    ex = _executive(designed, "benchmark2d", compiled)
    dt = ex.scheduler.base_tick_ns
    ex.tick(SensorFrame(0, np.array([0.3, -0.2])))
    first = ex.last_record.step.u.copy()
    ex.tick(SensorFrame(dt, np.array([1e308, 1e308])))
    assert ex.last_record.event == "nonfinite_command"
    assert ex.last_record.step.u.tobytes() == first.tobytes()


@pytest.mark.parametrize("n, m, n_terms", [(2, 1, 3), (5, 1, 4), (6, 3, 6)])
def test_the_compiled_views_of_the_block_are_the_packed_parts(n, m, n_terms):
    """block_views (compiled) cuts the block where pack_block put each part: the same
    addresses, shapes and values."""
    from fsw.laws import thetad_kernel

    rng = np.random.default_rng(n)
    layout = thetad_kernel.block_layout(n, m, n_terms)
    parts = {name: rng.standard_normal(shape) for name, shape in layout}
    block, views = thetad_kernel.pack_block(n, m, n_terms, parts)
    compiled = thetad_kernel.block_views(block, n, m, n_terms)
    assert len(compiled) == len(layout)
    for (name, shape), view in zip(layout, compiled):
        assert view.shape == shape and view.ctypes.data == views[name].ctypes.data, name
        assert view.tobytes() == parts[name].tobytes(), name


def test_the_law_reads_and_writes_its_block(designed):
    """The law's arrays are views of its block: what the compiled tick writes there is what
    the law's result reads."""
    law = _executive(designed, "benchmark2d", True).fsw.law
    for name in ("_out", "_terms", "_work", "_a_x", "_b_x", "_t0_buf", "_q", "_a0"):
        assert np.shares_memory(getattr(law, name), law._block), name


def test_the_j2_model_prepares_inside_the_compiled_tick_with_the_same_bits():
    """J2: the plant's compiled prepare and feed-forward (NativePrepare) run inside the
    compiled tick; over noisy, invalid, non-finite and stale measurements, an invalid streak to
    SAFE and back, anytime plans of 1, 2 and all terms and frames past the horizon, the
    records, the commands (feed-forward included), the mode changes and what the plant keeps
    of each frame are the readable path's bits."""
    from sim.engine.vehicles import make_truth

    sc = load_scenario("j2formation", {"horizon": "", "tf": 400.0})
    table = design_for(sc)
    rng = np.random.default_rng(12)
    truth = make_truth(plan_of(sc))
    period = 10_000_000_000
    frames = []
    for i in range(60):
        x = truth.measurement()[0].copy()
        x[:6] += 1e-4 * rng.standard_normal(6)
        if i % 13 == 5:
            x[2] = np.nan
        t = i * period - (period if i % 19 == 7 else 0)           # stale now and then
        frames.append(SensorFrame(t, x, not (20 <= i < 32 or i % 17 == 3)))
        truth.propagate(np.zeros(3), period)
    runs = []
    for compiled in (True, False):
        ex = build_executive_of(load_scenario("j2formation", {"horizon": "", "tf": 400.0}), table)
        assert ex.tick_path == "numba" and ex.fsw.native_prepare is not None
        if not compiled:
            ex._compiled = None
        ex.fsw.budget = CycleBudget(10**9, "anytime", base_ns=10**8, per_term_ns=10**8)
        for i, frame in enumerate(frames):
            ex.fsw.budget.budget_ns = (15, 25, 100)[i % 3] * 10**7    # plans 1, 2, all terms
            ex.tick(frame)
        runs.append(ex)
    fast, slow = runs
    for column in ("u", "contributions", "term_norms", "gain_cycle", "terms_used",
                   "terms_planned"):
        assert np.asarray(fast.records.column(column)).tobytes() == \
            np.asarray(slow.records.column(column)).tobytes(), column
    assert list(fast.records.column("event")) == list(slow.records.column("event"))
    assert {"none", "invalid_input", "stale_input", "mode_command"} <= set(
        fast.records.column("event"))
    assert {1, 2, 3} <= set(fast.records.column("terms_planned"))
    assert fast.modes.changes == slow.modes.changes
    assert [c.new for c in fast.modes.changes] == ["active", "safe", "active", "complete"]
    a, b = fast.fsw.plant, slow.fsw.plant
    # the compiled path keeps the last preparation packed until a method reads it: the
    # feed-forward (a reader) and the context a design reads see the readable path's values
    assert a._adopted is not None
    assert a.feedforward().tobytes() == b.feedforward().tobytes()
    assert a.reference_context().tobytes() == b.reference_context().tobytes()
    for name in ("chief", "_ref", "_nff", "_nref", "_nctx"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    assert (a._nrates, a.t_s, a._ff_ready) == (b._nrates, b.t_s, b._ff_ready)
    # a frame of another size than the measurement's is left to the readable tick
    assert fast._compiled(SensorFrame(0, np.zeros(6), True), None, 0) is None


def test_a_compiled_prepare_that_does_not_fit_the_plant_is_refused():
    from fsw.errors import ConfigError
    from fsw.native.sdc import NativePrepare
    from fsw.plants import j2_native

    plant = load_scenario("j2formation", {}).plant        # on its compiled model
    good = plant.native_prepare()
    assert good.check(plant) is good
    for bad, words in ((good._replace(out_size=8), r"out_size 8 < n \+ m = 9"),
                       (good._replace(measured=6), "reads 6 measured values"),
                       (good._replace(function=j2_native.a_native_mean), "signature"),
                       (good._replace(params=np.zeros(3, dtype=np.float32)), "float64")):
        with pytest.raises(ConfigError, match=words):
            bad.check(plant)
    assert isinstance(good, NativePrepare)
