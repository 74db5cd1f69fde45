"""A gain table is flown only if it was designed for this plant and these design inputs, and
only once every array has the shape its metadata implies (docs/reliability.md, "Trust")."""

from __future__ import annotations

import io
import re
import json
import zipfile

import numpy as np
import pytest

from config.plan import plan_of
from fsw.gains.match import load_matching
from config.scenario import load_scenario
from fsw.errors import ConfigError, GainTableError
from fsw.gains import table as gain_table
from fsw.gains.table import GainTable, compute_hash
from sim.engine.run import design_for

SHORT = {"tf": 0.5, "dt": 0.01}


def _designed(tmp_path, name="benchmark2d", **overrides):
    scenario = load_scenario(name, {**SHORT, **overrides})
    return gain_table.save(design_for(scenario), tmp_path / f"{name}-{len(overrides)}.npz")


def _forged(path, out, meta=None, **arrays):
    """The table at ``path`` with its metadata and arrays changed and its hash recomputed (what
    an edit by someone who knows the format gives)."""
    with np.load(path) as data:
        old_meta = json.loads(str(data["meta_json"]))
        names = gain_table.array_names(old_meta)
        payload = {k: data[k] for k in names}
    meta = {**old_meta, **(meta or {})}
    payload.update(arrays)
    payload["meta_json"] = np.array(json.dumps(meta, sort_keys=True))
    payload["content_hash"] = np.array(compute_hash(meta, payload))
    np.savez(out, **payload)
    return out


def _basis(name, sets):
    """The design a run of scenario ``name`` with ``sets`` must boot from."""
    return plan_of(load_scenario(name, sets)).table_basis.design


def test_its_own_table_is_accepted(tmp_path):
    path = _designed(tmp_path)
    assert load_matching(path, _basis("benchmark2d", SHORT)).cycles == 50


@pytest.mark.parametrize("designed, flown, words", [
    (("van_der_pol",), {}, "plant 'van_der_pol', this scenario flies 'benchmark2d'"),
    (("benchmark2d",), {"Q": [10.0, 10.0]}, "Q differs"),
    (("benchmark2d",), {"R": [2.0, 3.0]}, "R⁻¹ differs"),
    (("benchmark2d",), {"n_terms": 2}, "n_terms = 3, this scenario's is 2"),
    (("benchmark2d",), {"d_terms": True}, "d_terms = false, this scenario's is true"),
    (("benchmark2d",), {"split": "initial", "x0": [0.5, -1.0]}, "the split's A0 differs"),
    (("benchmark2d",), {"ill_conditioned": "error"}, "ill_conditioned = 't0_only'"),
    (("benchmark2d",), {"discrete": True}, "form 'continuous', this scenario flies 'discrete'"),
])
def test_a_table_for_another_design_is_refused_naming_the_difference(tmp_path, designed, flown,
                                                                     words):
    if designed[0] == "van_der_pol":
        from pathlib import Path
        plant_file = Path(__file__).resolve().parents[1] / "scenarios" / "van_der_pol.py"
        scenario = load_scenario(str(plant_file), SHORT)
        path = gain_table.save(design_for(scenario), tmp_path / "vdp.npz")
    else:
        path = _designed(tmp_path)
    with pytest.raises(ConfigError, match="was not designed for this scenario") as err:
        load_matching(path, _basis("benchmark2d", {**SHORT, **flown}))
    assert words in str(err.value)


def test_a_forged_plant_name_is_refused_by_what_it_holds(tmp_path):
    """The metadata says benchmark2d (hash recomputed), the arrays are another design's."""
    path = _designed(tmp_path, Q=[10.0, 10.0])
    forged = _forged(path, tmp_path / "forged.npz", meta={"plant": "benchmark2d"})
    with pytest.raises(ConfigError, match="Q differs"):
        load_matching(forged, _basis("benchmark2d", SHORT))


def test_a_forged_plant_parameter_is_named(tmp_path):
    path = _designed(tmp_path, name="rlv", tf=1000.0, dt=20.0)
    meta = json.loads(str(np.load(path)["meta_json"]))
    key = sorted(meta["plant_params"])[0]
    params = {**meta["plant_params"], key: "forged"}
    forged = _forged(path, tmp_path / "forged.npz", meta={"plant_params": params})
    with pytest.raises(ConfigError, match=f"plant parameter '{key}' = 'forged'"):
        load_matching(forged, _basis("rlv", {"tf": 1000.0, "dt": 20.0}))


@pytest.mark.parametrize("name, shape", [("T0", (1, 2, 2)), ("eps", (50, 1)), ("eps", (50, 5)),
                                         ("lyap_m", (49, 2, 2)), ("usable", (50, 2))])
def test_an_array_of_the_wrong_shape_is_refused_before_any_kernel(tmp_path, name, shape):
    path = _designed(tmp_path)
    bad = np.zeros(shape, dtype=np.load(path)[name].dtype)
    forged = _forged(path, tmp_path / "forged.npz", **{name: bad})
    with pytest.raises(GainTableError, match=f"array '{name}' is .* "
                       f"{re.escape(str(tuple(shape)))}, expected"):
        gain_table.load(forged)


def test_an_array_of_the_wrong_dtype_is_refused(tmp_path):
    path = _designed(tmp_path)
    forged = _forged(path, tmp_path / "forged.npz", T0=np.load(path)["T0"].astype(np.float32))
    with pytest.raises(GainTableError, match="array 'T0' is float32"):
        gain_table.load(forged)


def test_grid_times_that_are_not_the_grid_are_refused(tmp_path):
    path = _designed(tmp_path)
    t_ns = np.load(path)["t_ns"].copy()
    t_ns[7] += 1
    forged = _forged(path, tmp_path / "forged.npz", t_ns=t_ns)
    with pytest.raises(GainTableError, match="'t_ns' is not the grid"):
        gain_table.load(forged)


def test_a_header_claiming_billions_of_elements_allocates_nothing(tmp_path):
    """A T0 header of 16e9 elements (hash over the metadata only would not catch it): refused
    from the header, before numpy allocates 238 GiB."""
    path = _designed(tmp_path)
    out = tmp_path / "huge.npz"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "T0.npy":
                buf = io.BytesIO()
                np.lib.format.write_array_header_1_0(
                    buf, {"descr": "<f8", "fortran_order": False, "shape": (4_000_000_000, 2, 2)})
                data = buf.getvalue() + b"\0" * 64
            dst.writestr(item, data)
    with pytest.raises(GainTableError, match=r"array 'T0' is float64 \(4000000000, 2, 2\)"):
        gain_table.load(out)


def test_metadata_implying_an_impossible_size_is_refused(tmp_path):
    path = _designed(tmp_path)
    forged = _forged(path, tmp_path / "forged.npz", meta={"n": 100000})
    with pytest.raises(GainTableError, match="metadata n = 100000"):
        gain_table.load(forged)


@pytest.mark.parametrize("meta", [{"n": 0}, {"m": "2"}, {"n_terms": True}, {"dt_ns": 3}])
def test_metadata_that_does_not_fit_is_named(tmp_path, meta):
    path = _designed(tmp_path)
    forged = _forged(path, tmp_path / "forged.npz", meta=meta)
    with pytest.raises(GainTableError, match="metadata"):
        gain_table.load(forged)


def test_a_table_built_in_memory_is_checked_too(tmp_path):
    table = gain_table.load(_designed(tmp_path))
    arrays = dict(table.arrays)
    arrays["eps"] = arrays["eps"][:, :1]
    with pytest.raises(GainTableError, match="array 'eps'"):
        GainTable(meta=table.meta, arrays=arrays)


def test_the_cli_refuses_a_table_of_another_plant_in_one_line(tmp_path, capsys):
    from pathlib import Path

    from sim.app.main import EXIT_BAD_INPUT, main

    plant_file = Path(__file__).resolve().parents[1] / "scenarios" / "van_der_pol.py"
    vdp = tmp_path / "vdp.npz"
    assert main(["design", str(plant_file), "--set", "tf=0.5", "--set", "dt=0.01",
                 "--out", str(vdp)]) == 0
    capsys.readouterr()
    code = main(["run", "benchmark2d", "--set", "tf=0.5", "--set", "dt=0.01", "--gains", str(vdp),
                 "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == EXIT_BAD_INPUT
    assert err.count("\n") == 1 and "plant 'van_der_pol'" in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()


FILTERED = {**SHORT, "estimator": "thetad", "sensor": {"noise_std": [0.05, 0.05], "seed": 2}}


def _flown_filter(tmp_path, path, **overrides):
    """The θ-D filter a run of benchmark2d with ``overrides`` builds from the table at ``path``."""
    from config.assembly import estimator_of

    plan = plan_of(load_scenario("benchmark2d", {**FILTERED, **overrides}))
    return estimator_of(plan, load_matching(path, plan.table_basis.design))


def test_a_table_for_the_thetad_filter_holds_the_filters_rows_and_they_are_flown(tmp_path):
    """Designed offline with the law's, under the same hash; the filter flies the stored rows,
    the same bits as a design of its own."""
    path = _designed(tmp_path, **FILTERED)
    table = gain_table.load(path)
    assert table.meta["filter"]["kind"] == "thetad_filter"
    assert table.meta["filter"]["rows"] == table.arrays["filter_p0"].shape[0] > 1
    flown = _flown_filter(tmp_path, path)
    assert flown.table_source == "gain table"
    own = _flown_filter(tmp_path, _designed(tmp_path, **SHORT))     # a table without the filter
    assert own.table_source == "designed at boot"
    assert np.array_equal(flown.table.p0, own.table.p0)
    assert np.array_equal(flown.table.lyap_m, own.table.lyap_m)


@pytest.mark.parametrize("flown, words", [
    ({"navigation": {"W": [0.01, 0.02]}}, "navigation.W"),
    ({"navigation": {"P0": [0.5, 0.5]}}, "navigation.P0"),
    ({"navigation": {"V": [0.0025, 0.01], "W": [0.05**2 / 0.5] * 2}}, "navigation.V"),
    ({"navigation": {"measured": ["x1"]}}, "navigation.H"),
])
def test_a_filter_table_for_other_navigation_settings_is_refused_naming_them(tmp_path, flown,
                                                                             words):
    path = _designed(tmp_path, **FILTERED)
    with pytest.raises(ConfigError, match="θ-D filter table was designed for another") as err:
        _flown_filter(tmp_path, path, **flown)
    assert words in str(err.value)


def test_an_altered_filter_row_is_refused_by_the_tables_hash(tmp_path):
    path = _designed(tmp_path, **FILTERED)
    with np.load(path) as data:
        meta = json.loads(str(data["meta_json"]))
        payload = {k: data[k] for k in gain_table.array_names(meta)}
        stored = str(data["content_hash"])
    payload["filter_p0"] = payload["filter_p0"] * (1 + 1e-12)
    payload["meta_json"], payload["content_hash"] = np.array(json.dumps(meta)), np.array(stored)
    np.savez(tmp_path / "altered.npz", **payload)
    with pytest.raises(GainTableError, match="does not match the stored"):
        gain_table.load(tmp_path / "altered.npz")
    forged = _forged(path, tmp_path / "short.npz", filter_p0=payload["filter_p0"][:-1])
    with pytest.raises(GainTableError, match="filter_p0"):
        gain_table.load(forged)
