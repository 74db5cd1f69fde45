"""Robustness sweeps: parsing, the grid, outputs."""

import json

import pytest

from fsw.errors import ConfigError
from sim.app.main import main
from sim.studies.sweep import Axis, parse_vary

ALIASES = {"h0": {"key": "x0", "index": 2, "unit": "ft"},
           "gamma0": {"key": "x0", "index": 1, "scale": 0.5, "unit": "deg"}}


def test_parse_vary_ranges_lists_aliases_and_indices():
    a = parse_vary("h0=8000:12000:5", ALIASES)
    assert a == Axis("h0", (8000.0, 9000.0, 10000.0, 11000.0, 12000.0), "x0", 2, 1.0, "ft")
    assert parse_vary("gamma0=-35,-25", ALIASES).scale == 0.5
    assert parse_vary("x0[1]=1:2:2", {}).index == 1
    assert parse_vary("n_terms=1:3:3", {}).key == "n_terms"


@pytest.mark.parametrize("text", ["h0", "h0=1:2", "h0=1:2:0", "h0=a,b"])
def test_bad_vary_is_named(text):
    with pytest.raises(ConfigError, match="--vary"):
        parse_vary(text, ALIASES)


def test_sweep_runs_the_grid_and_writes_table_and_figure(capsys, tmp_path):
    code = main(["sweep", "benchmark2d", "--vary", "x0[0]=0.5:1.0:2", "--vary", "n_terms=1,3",
                 "--set", "tf=0.2", "--out", str(tmp_path), "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert len(report["cases"]) == 4
    assert [(c["x0[0]"], c["n_terms"]) for c in report["cases"]] == [
        (0.5, 1.0), (0.5, 3.0), (1.0, 1.0), (1.0, 3.0)]
    assert json.loads((tmp_path / "sweep.json").read_text())["cases"] == report["cases"]


@pytest.mark.slow
def test_rlv_altitude_sweep_lands_every_case(capsys, tmp_path):
    code = main(["sweep", "rlv", "--vary", "h0=9000:11000:2", "--out", str(tmp_path), "--json"])
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["success_rate"] == 1.0
    png = tmp_path / "sweep.png"
    assert png.is_file() and png.stat().st_size > 20_000


def test_unknown_sweep_key_exits_2(capsys, tmp_path):
    code = main(["sweep", "benchmark2d", "--vary", "mass=1:2:2", "--out", str(tmp_path)])
    assert code == 2 and "mass" in capsys.readouterr().err
