"""A logged run's scenario, rebuilt without running any code the log names.

A log records its resolved configuration, whose ``plant`` key names the plant: one of thetad's
built-in plants (``fsw.plants.<module>:<Class>``, thetad's own code) or a user's plant file.
Reading a log must not run code it names (a log someone sent you could name any file), so:

- a built-in plant is loaded as it is;
- any other plant is loaded only from a file the user gives explicitly (``--plant FILE`` on
  ``verify``, ``replay`` and ``plot``: :attr:`replay.log_reader.RunLog.plant_file`), and only if
  its SHA-256 is the one the log recorded (``run.plant_sha256``; logs from before it was
  recorded say so and take the file unchecked);
- no scenario file the log names is read: the scenario is rebuilt from the logged values alone.
"""

from __future__ import annotations

import hashlib
import json
import pkgutil
import re
from pathlib import Path

from config.scenario import Scenario, builtin_names, scenario_of_values
from fsw.errors import ConfigError
from fsw.plant import BUILTIN_PLANTS
from replay.log_errors import LogError
from replay.log_reader import RunLog
from replay.migrations import MigrationError, migrated, version_of

_BUILTIN_SPEC = re.compile(re.escape(BUILTIN_PLANTS)
                           + r"\.([A-Za-z_][A-Za-z0-9_]*):[A-Za-z_][A-Za-z0-9_]*")


def builtin_plant(spec: object) -> bool:
    """Whether a plant spec names one of thetad's own plants (a module of
    :data:`fsw.plant.BUILTIN_PLANTS`), judged from the text alone: nothing is imported."""
    import fsw.plants

    match = _BUILTIN_SPEC.fullmatch(spec) if isinstance(spec, str) else None
    return match is not None and match.group(1) in {
        m.name for m in pkgutil.iter_modules(fsw.plants.__path__)}


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def logged_config(log: RunLog) -> dict:
    """The log's resolved configuration, migrated to this thetad's keys
    (:mod:`replay.migrations`: a key added since the log's config version takes the value
    that reproduces the run).

    Raises
    ------
    LogError
        When the log has none, it is not a JSON object, or no migration makes it whole.
    """
    run = log.run
    if "config" not in run:
        raise LogError(f"log '{log.path}': run metadata has no 'config'")
    try:
        config = json.loads(run["config"])
    except ValueError:
        raise LogError(f"log '{log.path}': its run config is not JSON") from None
    if not isinstance(config, dict):
        raise LogError(f"log '{log.path}': its run config is a {type(config).__name__}, "
                       f"expected a JSON object")
    try:
        return migrated(config, version_of(run.get("config_version")))
    except MigrationError as exc:
        raise LogError(f"log '{log.path}': {exc}") from None


def scenario_of(log: RunLog) -> Scenario:
    """The scenario the log's run flew (see the module docstring).

    Raises
    ------
    ConfigError
        The log's plant is a user's file and no ``--plant`` was given, or the given file is not
        the logged one; a built-in plant's log given a ``--plant``.
    LogError
        The log's configuration is missing or malformed.
    """
    config = logged_config(log)
    spec = config.get("plant")
    source = _source_name(log)
    if builtin_plant(spec):
        if log.plant_file is not None:
            raise ConfigError(f"--plant {log.plant_file}: the log's plant is the built-in {spec}; "
                              f"give no --plant")
        return scenario_of_values(config, source)
    if log.plant_file is None:
        raise ConfigError(f"log '{log.path}': its plant is the user plant {spec!r}; reading a "
                          f"log never runs code it names: give that plant file explicitly "
                          f"(--plant FILE) to re-execute or draw this log")
    plant_file = Path(log.plant_file)
    if not plant_file.is_file() or plant_file.suffix != ".py":
        raise ConfigError(f"--plant {plant_file}: expected a plant .py file")
    logged = log.run.get("plant_sha256")
    actual = file_sha256(plant_file)
    if logged is not None and actual != logged:
        raise ConfigError(f"--plant {plant_file}: its SHA-256 {actual[:16]}… is not the logged "
                          f"plant's {logged[:16]}… (another version of the plant file)")
    _, _, class_name = str(spec).partition(".py:")     # the class that flew, when named
    plant = f"{plant_file}:{class_name}" if class_name else str(plant_file)
    return scenario_of_values({**config, "plant": plant}, source)


def _source_name(log: RunLog) -> str:
    """What errors call the logged scenario: its built-in name, else "log PATH"."""
    source = log.run.get("source", "")
    if source.endswith(".toml") and "/" not in source and source[:-5] in builtin_names():
        return source
    return f"log '{log.path}'"
