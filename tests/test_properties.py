"""Property-based tests (hypothesis): the Lyapunov solve and the θ-D step on random stabilizable
systems, and the input paths (MCAP reader, MAVLink parser) on arbitrary bytes."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fsw.gains import lyapunov
from fsw.plant import Plant

SETTINGS = settings(max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


@st.composite
def stabilizable_systems(draw, max_n=4):
    """(A, B) with B of full column rank drawn from a seed; (A, B) stabilizable by construction
    (checked with the ARE: it has a stabilizing solution)."""
    n = draw(st.integers(2, max_n))
    m = draw(st.integers(1, min(2, n)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    a = rng.normal(scale=draw(st.floats(0.1, 3.0)), size=(n, n))
    b = rng.normal(size=(n, m))
    return a, b


def _closed_loop(a, b):
    q, r = np.eye(a.shape[0]), np.eye(b.shape[1])
    p = sla.solve_continuous_are(a, b, q, r)
    return a - b @ np.linalg.solve(r, b.T @ p)


@SETTINGS
@given(stabilizable_systems(max_n=6), st.integers(0, 2**32 - 1))
def test_lyapunov_solve_is_finite_and_solves_the_equation(system, seed):
    a_cl = _closed_loop(*system)
    factor = lyapunov.factorize(a_cl)
    assert np.isfinite(factor.cond) and np.isfinite(factor.kappa_v)   # Hurwitz: never singular
    c = np.random.default_rng(seed).normal(size=a_cl.shape)
    c = c + c.T
    t = lyapunov.solve(factor.v, factor.w, factor.m, c)
    assert np.all(np.isfinite(t))
    residual = np.linalg.norm(t @ a_cl + a_cl.T @ t - c)
    # backward stable up to the conditioning of the eigenbasis and of the operator itself
    bound = 1e-12 * factor.kappa_v ** 2 * factor.cond * np.linalg.norm(c) + 1e-12
    assert residual <= bound, (residual, bound)


class RandomPlant(Plant):
    """ẋ = (A0 + c·diag(tanh x)) x + B0 u: a nonlinear plant around a random stabilizable pair."""

    name = "random_test"
    control_units = ()

    def __init__(self, a0, b0, c):
        n, m = b0.shape
        self.state_names = tuple(f"x{i}" for i in range(n))
        self.state_units = ("1",) * n
        self.control_names = tuple(f"u{i}" for i in range(m))
        self.control_units = ("1",) * m
        self.defaults = {"x0": [1.0] * n, "Q": [1.0] * n, "R": [1.0] * m, "S_f": [1.0] * n,
                         "tf": 1.0, "dt": 0.05}
        super().__init__()
        self._a0, self._b0, self._c = a0, b0, c

    def f(self, x):
        return self.A(x) @ x

    def A(self, x):
        return self._a0 + self._c * np.diag(np.tanh(x))

    def B(self, x):
        return self._b0

    def A0(self):
        return self._a0

    def g0(self):
        return self._b0


@SETTINGS
@given(stabilizable_systems(), st.floats(0.0, 0.5), st.integers(0, 2**32 - 1),
       st.sampled_from(["matrix", "control"]))
def test_thetad_step_is_finite_sums_its_terms_and_respects_the_series_bound(
        system, c, seed, guard_measure):
    from fsw.laws.thetad import ThetaDLaw, ThetaDSettings
    from tests.conftest import design_for_plant

    a0, b0 = system
    plant = RandomPlant(a0, b0, c)
    try:
        table = design_for_plant(plant, n_terms=4)
    except Exception as exc:                      # only the documented refusals
        from fsw.errors import DesignError
        assert isinstance(exc, DesignError), repr(exc)
        return
    law = ThetaDLaw(plant, table, ThetaDSettings(n_terms=4, guard="truncate",
                                                 guard_measure=guard_measure))
    rng = np.random.default_rng(seed)
    for k in (0, table.cycles // 2, table.cycles - 1):
        x = rng.normal(scale=2.0, size=a0.shape[0])
        res = law.step(k, x)
        assert np.all(np.isfinite(res.u)) and 1 <= res.terms_used <= 4
        total = res.contributions[0].copy()
        for row in res.contributions[1:res.terms_used]:
            total += row
        assert np.array_equal(total, res.u)                         # u is the sum of its terms
        used = res.term_norms[:res.terms_used]
        assert np.all(np.diff(used) <= 0)                           # the guard's series bound
        assert np.all(res.contributions[res.terms_used:] == 0)
        if guard_measure == "control":                              # ‖u‖ ≤ used · ‖T0 share‖
            assert np.linalg.norm(res.u) <= res.terms_used * used[0] * (1 + 1e-12)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=4096))
def test_the_mcap_reader_on_arbitrary_bytes_raises_only_log_error(tmp_path_factory, data):
    from replay.log_reader import LogError, read_log

    path = tmp_path_factory.mktemp("fuzz") / "x.mcap"
    path.write_bytes(data)
    try:
        log = read_log(path)
    except LogError:
        return
    assert log.count() >= 0


@pytest.fixture(scope="module")
def small_log(tmp_path_factory):
    from sim.engine.run import run_scenario
    from config.scenario import load_scenario

    d = tmp_path_factory.mktemp("log")
    run_scenario(load_scenario("benchmark2d", {"tf": 0.05}), d / "g.npz", log_path=d / "r.mcap",
                 flush_every=10)
    return (d / "r.mcap").read_bytes()


@settings(max_examples=100, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_the_mcap_reader_on_damaged_logs_recovers_or_raises_log_error(tmp_path_factory, small_log,
                                                                      data):
    from replay.log_reader import LogError, read_log

    raw = bytearray(small_log)
    cut = data.draw(st.integers(0, len(raw)))
    flips = data.draw(st.lists(st.tuples(st.integers(0, len(raw) - 1), st.integers(1, 255)),
                               max_size=8))
    for at, xor in flips:
        raw[at] ^= xor
    path = tmp_path_factory.mktemp("fuzz") / "damaged.mcap"
    path.write_bytes(bytes(raw[:cut]))
    try:
        log = read_log(path)
    except LogError:
        return
    for msgs in log.messages.values():
        assert all(isinstance(m, dict) for m in msgs)


@pytest.fixture(scope="module")
def flight_server(tmp_path_factory):
    from fsw.gains import table as gain_table
    from sim.engine.run import design_for
    from sim.engine.hil import loopback_flight
    from config.scenario import load_scenario

    scenario = load_scenario("benchmark2d", {"tf": 0.1})
    gains = tmp_path_factory.mktemp("hil") / "g.npz"
    gain_table.save(design_for(scenario), gains)
    return loopback_flight(scenario, gains)


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(st.binary(max_size=600),
                 st.tuples(st.integers(0, 10**6), st.lists(st.floats(allow_nan=True), min_size=2,
                                                           max_size=2),
                           st.lists(st.tuples(st.integers(0, 400), st.integers(1, 255)),
                                    max_size=4))))
def test_the_mavlink_input_path_never_raises(flight_server, item):
    from telemetry.mavlink_hil import SIM_SYSTEM_ID, HilCodec

    if isinstance(item, bytes):
        datagram = item
    else:                                   # a real state frame, maybe with flipped bytes
        t_us, x, flips = item
        raw = bytearray(HilCodec(SIM_SYSTEM_ID).state(t_us * 1000, 0, np.array(x), True, None))
        for at, xor in flips:
            if at < len(raw):
                raw[at] ^= xor
        datagram = bytes(raw)
    reply = flight_server.handle(datagram)
    assert reply is None or isinstance(reply, bytes)
    assert all(np.all(np.isfinite(r.step.u)) for r in flight_server.executive.records)
