"""The convergence certificate (``thetad certify``): the guard's ratio test over an envelope and
every gain row, checked against the one-case law, and its use in runs."""

import json

import numpy as np
import pytest

from config.plan import settings_of
from config.scenario import load_scenario
from fsw.errors import ConfigError
from fsw.analysis.certificate import Certificate, Envelope, certify, envelope_of, parse_box
from fsw.laws.thetad import ThetaDLaw
from fsw.laws.base import GUARD_NONE
from sim.app.main import main
from config.plan import plan_of
from sim.engine.boot import initial_state
from sim.engine.run import design_for, run_scenario

CASE3 = {"x0": [10.0, 10.0], "tf": 0.3}


@pytest.fixture(scope="module")
def case3():
    """Case III's table over a short horizon, and its certificate over x ∈ [-3, 3]²."""
    scenario = load_scenario("benchmark2d", CASE3)
    table = design_for(scenario)
    env = envelope_of(scenario.plant.state_names, initial_state(plan_of(scenario)),
                      {"x1": [-3.0, 3.0], "x2": [-3.0, 3.0]}, points=13)
    return scenario, table, certify(scenario.plant, table, settings_of(scenario), env)


def test_the_certificate_is_the_guards_test_of_the_one_case_law(case3):
    """At sampled (row, grid state) pairs, converged exactly where the one-case law with the
    truncate guard uses every term."""
    scenario, table, cert = case3
    law = ThetaDLaw(scenario.plant, table, settings_of(scenario))
    grid = cert.envelope.grid()
    rng = np.random.default_rng(3)
    checked = {True: 0, False: 0}
    for k in rng.integers(0, table.cycles, 12):
        for g in rng.integers(0, grid.shape[0], 25):
            step = law.step(int(k), grid[g])
            full = step.guard == GUARD_NONE and step.terms_used == law.n_terms
            assert bool(cert.converged[k, g]) == full, (k, grid[g])
            checked[full] += 1
    assert checked[True] > 20 and checked[False] > 20          # both sides of the boundary


def test_the_benchmark_series_converges_in_a_band_of_x1(case3):
    """ΔA = diag(−x1², x1²) depends on x1 alone: the region is a band |x1| ≤ c, every x2."""
    _, _, cert = case3
    env = cert.envelope
    every_row = np.all(cert.converged, axis=0).reshape(env.points)
    x1 = env.axes()[0]
    inside = every_row.all(axis=1)
    assert np.array_equal(inside, every_row.any(axis=1))         # independent of x2
    assert inside[x1 == 0.0].all() and not inside[np.abs(x1) == 3.0].any()
    assert 0.0 < cert.converged_fraction() < 1.0


def test_certifies_needs_every_corner_of_the_cell(case3):
    _, _, cert = case3
    assert cert.certifies(0, np.array([0.1, 0.2])) is True
    assert cert.certifies(0, np.array([2.9, 0.0])) is False
    assert cert.certifies(0, np.array([3.5, 0.0])) is None      # outside the envelope
    assert cert.certifies(cert.rows, np.array([0.0, 0.0])) is None


def test_save_load_round_trip_and_refusals(case3, tmp_path):
    scenario, table, cert = case3
    path = tmp_path / "certificate.npz"
    cert.save(path)
    again = Certificate.load(path)
    assert np.array_equal(again.converged, cert.converged)
    assert again.table_hash == table.content_hash and again.envelope.points == (13, 13)
    (tmp_path / "junk.npz").write_bytes(b"not a certificate")
    with pytest.raises(ConfigError, match="cannot read"):
        Certificate.load(tmp_path / "junk.npz")
    other = load_scenario("benchmark2d", {**CASE3, "tf": 0.2, "certificate": str(path)})
    with pytest.raises(ConfigError, match="certifies gain table"):
        run_scenario(other, tmp_path / "g.npz")


def test_box_text_is_checked():
    assert parse_box("x1=-10:10,x2=3", ("x1", "x2")) == {"x1": (-10.0, 10.0), "x2": (3.0, 3.0)}
    for bad, word in (("x3=0:1", "x3"), ("x1=1:0", "LO <= HI"), ("x1=a:b", "numbers")):
        with pytest.raises(ConfigError, match=word):
            parse_box(bad, ("x1", "x2"))


def test_guard_trips_fall_outside_the_certified_region(case3, tmp_path):
    """Case III trips the guard while |x1| is large; none of those trips is at a certified
    state. A certificate that (wrongly) certifies everything makes every trip an event."""
    scenario, _, cert = case3
    path = tmp_path / "certificate.npz"
    cert.save(path)
    res = run_scenario(load_scenario("benchmark2d", {**CASE3, "certificate": str(path)}),
                       tmp_path / "a.npz")
    trips = sum(g == "truncated" for g in res.guard)
    assert trips > 100 and "guard_trip_in_certified_region" not in res.events
    box = Envelope(("x1", "x2"), np.array([-50.0, -50.0]), np.array([50.0, 50.0]), (3, 3))
    wrong = Certificate(box, np.ones((cert.rows, 9), dtype=bool), np.zeros((cert.rows, 9)),
                        cert.table_hash, cert.meta)
    wrong.save(path)
    res = run_scenario(load_scenario("benchmark2d", {**CASE3, "certificate": str(path)}),
                       tmp_path / "b.npz")
    inside = [bool(np.all(np.abs(x) <= 50.0)) for x in res.x[:-1]]
    expected = sum(g == "truncated" and ok for g, ok in zip(res.guard, inside))
    assert 0 < expected < trips                        # x2 leaves the box while the guard trips
    assert res.events.count("guard_trip_in_certified_region") == expected


def test_certify_command_json_and_figure(capsys, tmp_path):
    code = main(["certify", "benchmark2d", "--set", "tf=0.05", "--box", "x1=-2:2,x2=-2:2",
                 "--points", "9", "--json", "--out-dir", str(tmp_path)])
    out, _ = capsys.readouterr()
    assert code == 0
    summary = json.loads(out)
    assert summary["pairs"] == 50 * 81 and 0.0 < summary["converged_fraction"] < 1.0
    assert summary["x0"]["certified_at_row0"] is True
    assert (tmp_path / "certificate.png").stat().st_size > 10_000
    assert (tmp_path / "certificate.npz").is_file()
    code = main(["certify", "benchmark2d", "--set", "tf=0.05", "--box", "x9=0:1",
                 "--out-dir", str(tmp_path)])
    assert code == 2 and "x9" in capsys.readouterr().err


def test_a_plant_context_is_predicted_along_the_rows_and_restored():
    """J2: A(e) at each row is the model's at that row's predicted chief; the plant's own
    context is back afterwards."""
    from fsw.analysis.certificate import predicted_contexts

    scenario = load_scenario("j2formation", {"horizon": "", "tf": 100.0})
    initial_state(plan_of(scenario))
    plant = scenario.plant
    z0 = plant.reference_context()
    zs = list(predicted_contexts(plant, np.array([0.0, 50.0, 100.0])))
    assert np.array_equal(zs[0], z0) and abs(zs[2][5] - z0[5]) > 1e-3   # the chief's θ moves
    e = np.array([1.0, 2.0, 3.0, 0.0, 0.0, 0.0])
    a_now = plant.A(e)
    with plant.held_context(100.0, zs[2]):
        a_later = plant.A(e)
    assert not np.array_equal(a_now, a_later) and np.array_equal(plant.A(e), a_now)


def test_a_campaign_counts_its_guard_trips_against_the_certificate(case3, capsys, tmp_path):
    """A Monte Carlo campaign over initial states: each case's row counts its guard trips and
    those inside the certified region (none: the trips are where the series diverges)."""
    _, _, cert = case3
    path = tmp_path / "certificate.npz"
    cert.save(path)
    code = main(["campaign", "benchmark2d", "--samples", "6", "--seed", "3", "--disperse",
                 "x0[0]=uniform(-3,3)", "--disperse", "x0[1]=uniform(-3,3)", "--set", "tf=0.3",
                 "--set", f"certificate={json.dumps(str(path))}", "--out", str(tmp_path / "c"),
                 "--json"])
    capsys.readouterr()
    assert code == 0
    rows = [json.loads(line) for line in (tmp_path / "c" / "rows.jsonl").read_text().splitlines()
            if '"case"' in line]                             # (the header line holds none)
    assert len(rows) == 6 and sum(r["guard_trips"] for r in rows) > 0
    assert all(r["trips_in_certified"] == 0 for r in rows)


def test_a_fixed_axis_and_the_box_edges_are_judged_by_their_own_nodes(case3):
    """A state off a fixed axis's value is outside the certificate; a state on the box's top
    edge is judged by the node it lies on, not by the cell below it."""
    _, _, cert = case3
    env = cert.envelope
    fixed = Envelope(("x1", "x2"), np.array([-3.0, 0.5]), np.array([3.0, 0.5]), (13, 1))
    one = Certificate(fixed, cert.converged[:, ::13][:, :13].copy(), cert.ratio[:, :13].copy(),
                      cert.table_hash, cert.meta)
    assert one.certifies(0, np.array([0.0, 0.5])) is not None
    assert one.certifies(0, np.array([0.0, 0.6])) is None
    top = env.axes()[0][-1]
    edge = Certificate(env, cert.converged.copy(), cert.ratio, cert.table_hash, cert.meta)
    grid = env.grid()
    at_top = np.flatnonzero((grid[:, 0] == top) & (grid[:, 1] == 0.0))[0]
    below = np.flatnonzero((grid[:, 0] == env.axes()[0][-2]) & (grid[:, 1] == 0.0))[0]
    edge.converged[0, at_top], edge.converged[0, below] = True, False
    assert edge.certifies(0, np.array([top, 0.0])) is True


def test_a_certificate_for_other_series_settings_is_refused(case3, tmp_path):
    scenario, _, cert = case3
    path = tmp_path / "certificate.npz"
    cert.save(path)
    for over, word in (({"guard_measure": "control"}, "guard_measure"), ({"theta": 0.5}, "theta")):
        with pytest.raises(ConfigError, match=word):
            run_scenario(load_scenario("benchmark2d", {**CASE3, **over,
                                                       "certificate": str(path)}),
                         tmp_path / "g.npz")


def test_under_the_hold_guard_the_latch_is_the_one_trip(case3, tmp_path):
    """guard = "hold" latches at its first trip: one trip, checked against the certificate
    (a certificate that certifies everything makes it the one event)."""
    from sim.engine.summary import summarize
    from sim.studies.outcomes import trip_counts

    _, _, cert = case3
    box = Envelope(("x1", "x2"), np.array([-50.0, -50.0]), np.array([50.0, 50.0]), (3, 3))
    path = tmp_path / "all.npz"
    Certificate(box, np.ones((cert.rows, 9), dtype=bool), np.zeros((cert.rows, 9)),
                cert.table_hash, cert.meta).save(path)
    res = run_scenario(load_scenario("benchmark2d", {**CASE3, "guard": "hold",
                                                     "certificate": str(path)}),
                       tmp_path / "h.npz")
    summary = summarize(res)
    assert summary["guard"].get("held", 0) > 1
    assert trip_counts(summary) == {"guard_trips": 1, "trips_in_certified": 1}


def test_certify_covers_the_thetad_filters_series_on_a_run_flown_on_it(tmp_path, capsys):
    import json

    from sim.app.main import main

    code = main(["certify", "benchmark2d", "--set", "tf=0.05", "--set", 'estimator="thetad"',
                 "--set", "sensor={noise_std=[0.05, 0.05]}", "--box", "x1=-2:2,x2=-2:2",
                 "--points", "5", "--out-dir", str(tmp_path), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    flt = summary["filter"]
    assert flt["rows"] >= 2 and flt["points"] == 25 and flt["pairs"] == 25 * flt["rows"]
    assert 0.0 < flt["converged_fraction"] <= 1.0
    assert (tmp_path / "filter_certificate.npz").is_file()
