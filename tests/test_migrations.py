"""Older logs replay through a migration table (replay/migrations.py), not legacy values in the
scenario: the table's keys, the version a log records, and what a log of each version gets."""

from __future__ import annotations

import dataclasses
import json

import pytest

from config.scenario import CONFIG_VERSION, ScenarioConfig, load_scenario
from replay.log_reader import read_log
from replay.log_scenario import logged_config
from replay.migrations import ADDED, MigrationError, migrated, version_of
from sim.engine.run import run_scenario


def test_every_migrated_key_is_a_scenario_key_added_in_a_known_version():
    keys = {f.name for f in dataclasses.fields(ScenarioConfig)}
    for key, (added_in, before) in ADDED.items():
        assert key in keys, key
        assert 2 <= added_in <= CONFIG_VERSION, key
        default = ScenarioConfig.__dataclass_fields__[key].default
        assert before != default, f"{key}: a migration to the default changes nothing"


def test_an_unversioned_log_gets_the_values_of_its_time_and_keeps_what_it_recorded():
    config = migrated({"model_kernel": "numba"}, version_of(None))
    assert config["model_kernel"] == "numba"            # recorded: kept
    assert config["sdc_kernel"] == "numpy" and config["time_to_go"] == "row"


def test_a_current_log_missing_a_key_is_refused_not_filled_in():
    with pytest.raises(MigrationError, match="lacks key 'time_to_go'"):
        migrated({"model_kernel": "numba"}, CONFIG_VERSION)


@pytest.mark.parametrize("recorded, words", [("x", "not a number"), ("0", "reads versions"),
                                             (str(CONFIG_VERSION + 1), "newer thetad")])
def test_a_config_version_this_thetad_cannot_read_is_named(recorded, words):
    with pytest.raises(MigrationError, match=words):
        version_of(recorded)


def test_a_run_records_its_config_version_and_replays_unmigrated(tmp_path):
    log_path = tmp_path / "run.mcap"
    run_scenario(load_scenario("benchmark2d", {"tf": 0.05}), tmp_path / "g.npz",
                 log_path=log_path)
    log = read_log(log_path)
    assert log.run["config_version"] == str(CONFIG_VERSION)
    assert logged_config(log) == json.loads(log.run["config"])
