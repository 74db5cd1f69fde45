"""Gain-table design policies, the file format, its hash, and booting the flight code from it."""

import numpy as np
import pytest

from fsw.errors import DesignError, GainTableError
from fsw.executive.flight_software import FlightSoftware
from fsw.gains import table as gain_table
from fsw.interfaces import SensorFrame
from fsw.laws.thetad import ThetaDLaw, ThetaDSettings
from fsw.plant import DeclaredSplit, Plant
from tests.conftest import StateDependentB, design_for_plant


class EndSingular(Plant, DeclaredSplit):
    """S_f = 0 and A0 = diag(1, -1): at tf, Acl = A0 has λ1 + λ2 = 0 (singular operator)."""

    name = "end_singular"
    state_names = ("a", "b")
    state_units = ("1", "1")
    control_names = ("u",)
    control_units = ("1",)
    defaults = {"x0": [1.0, 1.0], "Q": [1.0, 0.0], "R": [1.0], "S_f": [0.0, 0.0],
                "tf": 1.0, "dt": 0.01}

    def f(self, x):
        return np.array([x[0] + 0.1 * x[1] ** 2, -x[1]])

    def A(self, x):
        return np.array([[1.0, 0.1 * x[1]], [0.0, -1.0]])

    def B(self, x):
        return np.array([[1.0], [0.0]])

    def A0(self):
        return np.diag([1.0, -1.0])

    def g0(self):
        return self.B(None)


def test_roundtrip_keeps_every_bit(tmp_path):
    table = design_for_plant(StateDependentB(), n_terms=3)
    path = gain_table.save(table, tmp_path / "g.npz")
    loaded = gain_table.load(path)
    assert loaded.content_hash == table.content_hash
    for name in gain_table.array_names(table.meta):
        assert np.array_equal(loaded.arrays[name], table.arrays[name]), name
    assert loaded.meta == table.meta


def test_altered_file_is_refused(tmp_path):
    table = design_for_plant(StateDependentB(), n_terms=3)
    arrays = dict(table.arrays)
    arrays["T0"] = arrays["T0"].copy()
    arrays["T0"][5, 0, 0] += 1e-12
    forged = gain_table.GainTable(meta=table.meta, arrays=arrays, content_hash=table.content_hash)
    path = gain_table.save(forged, tmp_path / "forged.npz")
    with pytest.raises(GainTableError, match="does not match"):
        gain_table.load(path)
    good = gain_table.save(table, tmp_path / "good.npz")
    with pytest.raises(GainTableError, match="differs from the expected"):
        gain_table.load(good, expected_hash="0" * 64)


def test_damaged_file_is_a_clear_error(tmp_path):
    path = tmp_path / "bad.npz"
    path.write_bytes(b"not a zip file")
    with pytest.raises(GainTableError, match="not a gain-table file"):
        gain_table.load(path)


def test_flight_software_boots_from_the_file(tmp_path):
    plant = StateDependentB()
    table = design_for_plant(plant, n_terms=3)
    path = gain_table.save(table, tmp_path / "g.npz")
    fsw = FlightSoftware.boot(plant, path, "thetad", ThetaDSettings(n_terms=3),
                              expected_hash=table.content_hash)
    x = np.array([0.4, 0.1])
    cmd, record = fsw.on_sensor(SensorFrame(t_ns=7 * table.dt_ns, x=x))
    direct = ThetaDLaw(plant, table, ThetaDSettings(n_terms=3)).step(7, x)
    assert record.gain_cycle == 7
    assert np.array_equal(cmd.u, direct.u)


def test_memory_is_quadratic_in_n_per_cycle():
    table = design_for_plant(StateDependentB(), n_terms=3)
    n = 2
    per_cycle = sum(table.arrays[k][0].size for k in ("T0", "lyap_v", "lyap_w", "lyap_m"))
    assert per_cycle == 4 * n * n


def test_singular_end_of_horizon_is_found_at_design_time():
    plant = EndSingular()
    # cond(L) grows like 2/(λ1 + λ2) → ∞ as t → tf; a limit of 50 flags the last cycles
    with pytest.raises(DesignError, match=r"cycle \d+ .*condition"):
        design_for_plant(plant, n_terms=3, cond_max=50.0, ill_conditioned="error")
    table = design_for_plant(plant, n_terms=3, cond_max=50.0)
    assert np.all(np.diff(table.lyap_cond[-10:]) > 0)
    usable = table.usable
    assert not usable[-1] and usable[0]
    assert table.meta["unusable_cycles"] == int(np.count_nonzero(~usable))
    law = ThetaDLaw(plant, table, ThetaDSettings(n_terms=3))
    res = law.step(table.cycles - 1, np.array([0.5, 0.5]))
    assert res.guard == "unusable" and res.terms_used == 1
    assert np.all(np.isfinite(res.u))


def test_unstabilizable_pair_is_refused():
    class Unstabilizable(EndSingular):
        def A0(self):
            return np.diag([-1.0, 1.0])      # the unstable mode has no input

    with pytest.raises(DesignError, match="not stabilizable"):
        design_for_plant(Unstabilizable(), n_terms=3)
