"""Scenarios: a plant plus data (TOML), resolved with command-line overrides and validated.

A scenario is either a built-in name (a TOML file in ``config/scenarios``) or the path of a Python
file defining a :class:`fsw.plant.Plant` subclass (``PLANT = MyPlant``, or the only subclass in
the file). Values resolve in this order, later winning: the plant's ``defaults``, the scenario
TOML, then ``--set KEY=VALUE`` overrides (VALUE parsed as TOML).
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import inspect
import math
import re
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

import numpy as np

from fsw.executive.budget import OVERRUN_POLICIES
from fsw.errors import ConfigError
from fsw.estimation.factory import ESTIMATOR_NAMES
from fsw.gains.design import ILL_CONDITIONED_POLICIES
from fsw.laws.factory import CONTROLLERS
from fsw.laws.sample_point import FREEZE_POINTS
from fsw.laws.thetad import (GUARD_MEASURES, GUARD_POLICIES, KERNELS, TIME_TO_GO,
                              UNUSABLE_POLICIES)
from fsw.plant import Plant, is_builtin_plant, validate_plant_class
from fsw.plant_guard import guard

NS_PER_S = 1_000_000_000

#: How simulated time relates to the wall clock (sim/engine/pacing.py).
PACING_MODES = ("fast", "realtime", "lockstep")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


#: What names a folder under runs/ (a scenario's name, a run's ``--name``): one folder name,
#: never a path.
_SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+=,@-]{0,99}")
SAFE_NAME_WORDS = ("a name (letters, digits and _ . + = , @ -, at most 100, not starting with . "
                   "or -, no ..)")


def is_safe_name(name: Any) -> bool:
    """Whether ``name`` can name a folder under runs/ without leaving it."""
    return isinstance(name, str) and bool(_SAFE_NAME.fullmatch(name)) and ".." not in name


def _in(lo: float, hi: float, lo_open: bool = False) -> Callable[[Any], bool]:
    """A check: a finite number in [lo, hi] (``lo_open``: in (lo, hi])."""
    return lambda v: (_is_number(v) and math.isfinite(v) and (v > lo if lo_open else v >= lo)
                      and v <= hi)


#: Longest horizon, run time or grid step accepted, s (or the schedule's unit): ~3 years, far
#: beyond any mission here, well inside the int64 nanoseconds every time is kept in.
MAX_SECONDS = 1e8
#: Fastest rate accepted, Hz (a 100 ns period).
MAX_RATE_HZ = 1e7
#: Latest log epoch, ns since 1970 (2500-01-01): with a run of up to :data:`MAX_SECONDS` after
#: it, every MCAP log time (uint64 ns) fits.
MAX_EPOCH_NS = 16_725_225_600 * NS_PER_S
#: Most RK4 truth steps per flight cycle.
MAX_TRUTH_SUBSTEPS = 10_000


def _is_numeric_array(v: Any) -> bool:
    if _is_number(v):
        return True
    if isinstance(v, list):
        return all(_is_numeric_array(e) for e in v)
    return False


def _parse_epoch(text: str):
    """The datetime of an ISO 8601 UTC string (``Z`` or an offset), or None."""
    from datetime import datetime

    try:
        value = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None
    return value if value.tzinfo is not None else None


def epoch_ns(text: str) -> int:
    """``log_epoch`` as integer ns since the Unix epoch."""
    from datetime import datetime, timezone

    delta = _parse_epoch(text) - datetime(1970, 1, 1, tzinfo=timezone.utc)
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000


def _choice(options: tuple[str, ...]) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: v in options), f"one of {list(options)}"


def _key(check_and_expect: tuple[Callable[[Any], bool], str] | Any, expect: str | None = None,
         default: Any = None):
    """A :class:`ScenarioConfig` field with its check and expectation (``_key(check, expect,
    default)`` or ``_key(_choice(...), default=...)``)."""
    if expect is None:
        check, expect = check_and_expect
    else:
        check = check_and_expect
    factory = (lambda d=default: type(d)(d)) if isinstance(default, (dict, list)) else None
    meta = {"check": check, "expect": expect}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


#: The version of the scenario's keys, recorded in every log (``run.config_version``). Raise it
#: when a key is added whose default changes what a run does, and enter the key, with the value
#: that reproduces runs made before it, in :data:`replay.migrations.ADDED`: older logs replay
#: with that value.
CONFIG_VERSION = 2


@dataclass(frozen=True)
class ScenarioConfig:
    """Every scenario key, typed, with its check and default: the one place defaults live (None
    means "from the plant's defaults, or required"; values are plain TOML: numbers, strings,
    tables, lists). Built once by :func:`load_scenario` after validation; ``Scenario.cfg``."""
    scenario: str = _key(is_safe_name, SAFE_NAME_WORDS + ": it names the run's folder", None)
    description: str = _key(lambda v: isinstance(v, str), "a string", "")
    plant: str = _key(lambda v: isinstance(v, str) and bool(v), "'module:Class' or a .py path",
                      None)
    plant_params: dict = _key(lambda v: isinstance(v, dict), "a table of numbers", {})
    x0: list | str = _key(
        lambda v: v == "measured" or (isinstance(v, list) and _is_numeric_array(v)),
        "a list of numbers, or \"measured\" (the first measurement, via the plant)", None)
    horizon: str = _key(
        lambda v: isinstance(v, str) and (v == "" or re.fullmatch(r"([0-9]*\.?[0-9]+)?T", v)),
        "\"\" or a multiple of the reference period such as \"0.6T\"", "")
    Q: float | list = _key(_is_numeric_array, "a number, a diagonal list or a matrix", None)
    R: float | list = _key(_is_numeric_array, "a number, a diagonal list or a matrix", None)
    S_f: float | list = _key(_is_numeric_array, "a number, a diagonal list or a matrix", None)
    tf: float = _key(_in(0, MAX_SECONDS, lo_open=True),
                     f"a positive number of seconds up to {MAX_SECONDS:g}", None)
    dt: float = _key(_in(0, MAX_SECONDS, lo_open=True),
                     f"a positive number of seconds up to {MAX_SECONDS:g}", None)
    controller: str = _key(_choice(CONTROLLERS), default="thetad")
    n_terms: int = _key(lambda v: _is_int(v) and v >= 1, "an integer >= 1", 3)
    theta: float = _key(lambda v: _is_number(v) and v != 0 and np.isfinite(v),
                        "a finite non-zero number", 1.0)
    guard: str = _key(_choice(GUARD_POLICIES), default="truncate")
    guard_measure: str = _key(_choice(GUARD_MEASURES), default="matrix")
    unusable: str = _key(_choice(UNUSABLE_POLICIES), default="t0_only")
    kernel: str = _key(_choice(KERNELS), default="numba")
    time_to_go: str = _key(_choice(TIME_TO_GO), default="exact")
    discrete: bool = _key(lambda v: isinstance(v, bool), "true or false (true: both laws designed "
                          "for the plant sampled at the flight rate)", False)
    discrete_freeze: str = _key(_choice(FREEZE_POINTS), default="midpoint")
    truth_kernel: str = _key(_choice(("numba", "numpy")), default="numba")
    model_kernel: str = _key(_choice(("numba", "numpy")), default="numba")
    sdc_kernel: str = _key(_choice(("numba", "numpy")), default="numba")
    d_terms: bool | str = _key(lambda v: isinstance(v, bool) or v == "auto",
                               "true, false or \"auto\" (k and l chosen at design time from "
                               "the actuator limit and x0_envelope)", False)
    d_k: str | float = _key(lambda v: v == "auto" or (_is_number(v) and 0 <= v < 1),
                            "\"auto\" or a number in [0, 1)", "auto")
    d_l: float = _key(_in(0, 1e9), "a finite number >= 0 (1/s)", 0.1)
    split: str = _key(_choice(("declared", "initial")), default="declared")
    cond_max: float = _key(lambda v: _is_number(v) and v > 1, "a number > 1", 1e12)
    kappa_max: float = _key(lambda v: _is_number(v) and v >= 1, "a number >= 1", 1e8)
    ill_conditioned: str = _key(_choice(ILL_CONDITIONED_POLICIES), default="t0_only")
    log_epoch: str = _key(lambda v: isinstance(v, str) and _parse_epoch(v) is not None
                          and 0 <= epoch_ns(v) <= MAX_EPOCH_NS,
                          "a UTC date and time from 1970 to 2500 such as "
                          "\"2000-01-01T12:00:00Z\" (MCAP log times are uint64 ns)",
                          "2000-01-01T12:00:00Z")
    factorization_tol: float = _key(lambda v: _is_number(v) and v >= 0,
                                    "a relative residual >= 0 (design refuses a plant whose "
                                    "A(x)x differs more from f(x))", 1e-6)
    truth_substeps: int = _key(lambda v: _is_int(v) and 1 <= v <= MAX_TRUTH_SUBSTEPS,
                               f"an integer from 1 to {MAX_TRUTH_SUBSTEPS}", 4)
    budget_us: float = _key(_in(0, MAX_SECONDS * 1e6),
                            f"a number of microseconds from 0 to {MAX_SECONDS * 1e6:g} (0: the "
                            f"cycle period)", 0)
    overrun: str = _key(_choice(OVERRUN_POLICIES), default="anytime")
    sensor: dict = _key(lambda v: isinstance(v, dict),
                        "a table (noise_std, bias, delay_cycles, dropout, seed)", {})
    actuator: dict = _key(lambda v: isinstance(v, dict), "a table (saturation, rate_limit)", {})
    process_noise: dict = _key(lambda v: isinstance(v, dict),
                               "a table (W, seed): the truth's process noise", {})
    estimator: str = _key(_choice(ESTIMATOR_NAMES), default="none")
    navigation: dict = _key(lambda v: isinstance(v, dict), "a table (x0, P0, W, V, substeps)",
                            {})
    truth_rate: float = _key(_in(0, MAX_RATE_HZ),
                             f"a rate in Hz from 0 to {MAX_RATE_HZ:g} (0: truth_substeps)", 0)
    rate: float = _key(_in(0, MAX_RATE_HZ),
                       f"a flight rate in Hz from 0 to {MAX_RATE_HZ:g} (0: 1/dt)", 0)
    t_max: float = _key(_in(0, MAX_SECONDS), f"a number of seconds from 0 to {MAX_SECONDS:g}",
                        0)
    truth: str = _key(lambda v: isinstance(v, str) and bool(v), "a truth model name", "plant")
    truth_params: dict = _key(lambda v: isinstance(v, dict), "a table of truth-model parameters",
                              {})
    sweep_aliases: dict = _key(lambda v: isinstance(v, dict), "a table of sweep aliases", {})
    kind: str = _key(_choice(("single", "consensus")), default="single")
    faults: list = _key(lambda v: isinstance(v, list) and all(isinstance(f, dict) for f in v),
                        "a list of fault tables", [])
    consensus: dict = _key(lambda v: isinstance(v, dict), "a table (followers, names, "
                           "adjacency, pinning, coupling, delay_cycles)", {})
    sweep_plot: dict = _key(lambda v: isinstance(v, dict), "a table {x = NAME, y = [NAMES]}", {})
    pacing: str = _key(_choice(PACING_MODES), default="fast")
    accel: float = _key(_in(1e-3, 1e6), "an acceleration factor from 0.001 to 1e6", 1.0)
    late_fraction: float = _key(_in(0, 1e3, lo_open=True),
                                "a positive fraction of the period (finite)", 0.1)
    lockstep_timeout_s: float = _key(_in(0, 3600, lo_open=True),
                                     "a positive number of seconds up to 3600", 1.0)
    telemetry_rate: float = _key(_in(0, MAX_RATE_HZ),
                                 f"a rate in Hz from 0 to {MAX_RATE_HZ:g} (0: every cycle)", 0)
    mode_rate: float = _key(_in(0, MAX_RATE_HZ),
                            f"a rate in Hz from 0 to {MAX_RATE_HZ:g} (0: every cycle)", 0)
    safe_after_invalid: int = _key(lambda v: _is_int(v) and v >= 1, "an integer >= 1", 10)
    envelope: dict = _key(lambda v: isinstance(v, dict) and all(
        isinstance(b, list) and len(b) == 2 and _is_numeric_array(b) for b in v.values()),
        "a table of state = [lo, hi] (the states 'thetad certify' covers)",
        {})
    x0_envelope: dict = _key(lambda v: isinstance(v, dict) and all(
        isinstance(b, list) and len(b) == 2 and _is_numeric_array(b) for b in v.values()),
        "a table of state = [lo, hi] (the initial states d_terms = \"auto\" must serve)", {})
    input_limit: str = _key(_choice(("none", "saturate")), default="none")
    certificate: str = _key(lambda v: isinstance(v, str), "a path to a 'thetad certify' "
                            "certificate.npz (\"\": none)", "")


#: key -> (check, expectation, default), derived from :class:`ScenarioConfig`.
_KEYS: dict[str, tuple[Callable[[Any], bool], str, Any]] = {
    f.name: (f.metadata["check"], f.metadata["expect"],
             f.default_factory() if f.default_factory is not MISSING else f.default)
    for f in fields(ScenarioConfig)}


@dataclass(frozen=True)
class Scenario:
    """A resolved, validated scenario.

    Attributes
    ----------
    values : dict
        Every key of the configuration with its resolved value (plain TOML types; what logs and
        summaries record).
    cfg : ScenarioConfig
        The same, as typed attributes (what the code reads).
    plant : Plant
        The instantiated plant.
    source : str
        Where the scenario came from (built-in TOML path or plant file).
    """

    values: dict[str, Any]
    plant: Plant
    source: str
    overrides: dict[str, Any] = field(default_factory=dict)
    #: The scenario whose design the flight software's gain table must be (a campaign case:
    #: its campaign's nominal scenario, whose table every case shares); None: this one.
    nominal: "Scenario | None" = field(default=None, repr=False, compare=False)
    #: The same values, typed (``scenario.cfg.n_terms``); built once from ``values``.
    cfg: ScenarioConfig = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "cfg", ScenarioConfig(**self.values))

    def __getitem__(self, key: str) -> Any:
        """``scenario["key"]``: the same as ``scenario.cfg.key`` (kept for scripts)."""
        return self.values[key]

    @property
    def dt_ns(self) -> int:
        """Flight cycle period, integer nanoseconds."""
        return _seconds_to_ns(self.values["dt"], "dt")

    @property
    def tf_ns(self) -> int:
        """Horizon, integer nanoseconds."""
        return _seconds_to_ns(self.values["tf"], "tf")

    @property
    def x0(self) -> np.ndarray | None:
        """Initial state (n,), state units; None when ``x0 = "measured"`` (see
        :func:`sim.engine.boot.initial_state`)."""
        if self.values["x0"] == "measured":
            return None
        return np.asarray(self.values["x0"], dtype=float)


def _seconds_to_ns(value: float, key: str) -> int:
    ns = int(round(float(value) * NS_PER_S))
    if ns <= 0:
        raise ConfigError(f"key '{key}': {value!r} s rounds to {ns} ns; expected > 0")
    return ns


def builtin_names() -> list[str]:
    """Names of the built-in scenarios."""
    pkg = resources.files("config.scenarios")
    return sorted(p.name[:-5] for p in pkg.iterdir() if p.name.endswith(".toml"))


def parse_override(text: str) -> tuple[str, Any]:
    """Parse one ``KEY=VALUE`` override; VALUE is TOML (a bare word is taken as a string).

    Raises
    ------
    ConfigError
        When there is no ``=`` or the value is not valid TOML.
    """
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.]*", key):
        raise ConfigError(f"--set {text!r}: bad key {key!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except RecursionError:
        raise ConfigError(f"--set {key}: the value is nested too deeply") from None
    except tomllib.TOMLDecodeError:
        if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", raw.strip()):
            value = raw.strip()
        else:
            raise ConfigError(f"--set {key}: value {raw!r} is not valid TOML") from None
    return key, value


def _load_module_from_file(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"thetad_user_plant_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"plant file '{path}': cannot be imported")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        raise ConfigError(f"plant file '{path}': raised {type(exc).__name__} on import: {exc}") from exc
    return module


def _plant_class_from_module(module: ModuleType, where: str, class_name: str | None) -> type[Plant]:
    if class_name is not None:
        cls = getattr(module, class_name, None)
    else:
        cls = getattr(module, "PLANT", None)
        if cls is None:
            found = [obj for _, obj in inspect.getmembers(module, inspect.isclass)
                     if issubclass(obj, Plant) and obj is not Plant
                     and obj.__module__ == module.__name__]
            if len(found) != 1:
                raise ConfigError(f"{where}: define PLANT = <your Plant subclass> (found "
                                  f"{len(found)} Plant subclasses)")
            cls = found[0]
    if isinstance(cls, Plant):
        cls = type(cls)
    if not (inspect.isclass(cls) and issubclass(cls, Plant)):
        raise ConfigError(f"{where}: {class_name or 'PLANT'} is not a fsw.plant.Plant subclass")
    return cls


def resolve_plant_class(spec: str, base_dir: Path | None = None) -> type[Plant]:
    """The Plant subclass named by ``spec``: ``package.module:Class`` or ``path/to/file.py[:Class]``."""
    path_part, _, class_name = spec.partition(":") if not spec.endswith(".py") else (spec, "", "")
    if path_part.endswith(".py"):
        path = Path(path_part)
        if not path.is_absolute() and base_dir is not None and not path.exists():
            path = base_dir / path
        if not path.is_file():
            raise ConfigError(f"key 'plant': file '{path_part}' not found")
        cls = _plant_class_from_module(_load_module_from_file(path), f"plant file '{path}'",
                                       class_name or None)
        cls.source_file = str(path.resolve())     # what the log fingerprints (run.plant_sha256)
        return cls
    try:
        module = importlib.import_module(path_part)
    except ImportError as exc:
        raise ConfigError(f"key 'plant': cannot import module '{path_part}': {exc}") from exc
    return _plant_class_from_module(module, f"plant module '{path_part}'", class_name or None)


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"scenario file '{path}': invalid TOML: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"scenario file '{path}': not UTF-8 text (byte {exc.start}); TOML is "
                          f"UTF-8") from None
    except RecursionError:
        raise ConfigError(f"scenario file '{path}': its values are nested too deeply") from None
    except OSError as exc:
        raise ConfigError(f"scenario file '{path}': unreadable: {exc}") from exc


def load_scenario(name_or_path: str, overrides: dict[str, Any] | None = None) -> Scenario:
    """Resolve and validate a scenario.

    Parameters
    ----------
    name_or_path : str
        A built-in scenario name, a scenario ``.toml`` file, or a plant ``.py`` file.
    overrides : dict, optional
        ``--set`` values, already parsed.

    Raises
    ------
    ConfigError
        Naming the bad key or value and where it came from.
    """
    overrides = _fold_dotted(dict(overrides or {}))
    source, base_values, base_dir = _base_of(name_or_path)
    _check_truth_steps(source, base_values, overrides)
    return _resolve(source, base_values, base_dir, overrides, "--set")


def _check_truth_steps(source: str, base: dict[str, Any], overrides: dict[str, Any]) -> None:
    """``truth_rate`` (non-zero) sets the truth's steps a cycle and ``truth_substeps`` is then
    unused: refuse the two given together (one source), and a ``--set truth_substeps`` that a
    scenario's own truth_rate would silently override."""
    for where, values in ((source, base), ("--set", overrides)):
        if values.get("truth_rate", 0) != 0 and "truth_substeps" in values:
            raise ConfigError(f"{where}: keys 'truth_rate' and 'truth_substeps' both given: a "
                              f"truth rate sets the truth's steps a cycle; give one of them")
    if ("truth_substeps" in overrides and "truth_rate" not in overrides
            and base.get("truth_rate", 0) != 0):
        raise ConfigError(f"--set truth_substeps: {source} sets truth_rate = {base['truth_rate']} "
                          f"Hz, which decides the truth's steps; add --set truth_rate=0 to use "
                          f"truth_substeps, or change truth_rate")


def scenario_of_values(values: dict[str, Any], source: str) -> Scenario:
    """A scenario from resolved values alone (a logged run's ``config``): no scenario file is
    read; the plant is what ``values["plant"]`` names (the caller decides whether that may be
    loaded: :mod:`replay.log_scenario`). Errors name ``source``."""
    return _resolve(source, {}, None, _fold_dotted(dict(values)), source)


def _base_of(name_or_path: str) -> tuple[str, dict[str, Any], Path | None]:
    """(source, base values, folder for relative plant paths) of a scenario argument."""
    base_values: dict[str, Any]
    if name_or_path.endswith(".py"):
        path = Path(name_or_path)
        if not path.is_file():
            raise ConfigError(f"scenario '{name_or_path}': plant file not found")
        source = str(path)
        base_values = {"scenario": path.stem, "plant": str(path)}
        base_dir = path.parent
    elif name_or_path.endswith(".toml"):
        path = Path(name_or_path)
        source = str(path)
        base_values = _read_toml(path)
        base_dir = path.parent
    else:
        names = builtin_names()
        if name_or_path not in names:
            hint = difflib.get_close_matches(name_or_path, names, n=1)
            raise ConfigError(f"scenario '{name_or_path}': unknown; built-in scenarios are {names}"
                              + (f" (did you mean '{hint[0]}'?)" if hint else "")
                              + ", or give a plant .py file")
        res = resources.files("config.scenarios") / f"{name_or_path}.toml"
        source = f"{name_or_path}.toml"
        base_values = tomllib.loads(res.read_text())
        base_dir = None
    return source, base_values, base_dir


def _resolve(source: str, base_values: dict[str, Any], base_dir: Path | None,
             overrides: dict[str, Any], override_origin: str) -> Scenario:
    """The validated scenario of ``base_values`` (from ``source``) with ``overrides`` (from
    ``override_origin``) over them."""
    dotted = overrides.pop(_DOTTED, {})
    _check_keys(base_values, source)
    _check_keys(overrides, override_origin)

    plant_spec = overrides.get("plant", base_values.get("plant"))
    if plant_spec is None:
        raise ConfigError(f"{source}: key 'plant' is required")
    plant_cls = resolve_plant_class(plant_spec, base_dir)

    values: dict[str, Any] = {k: v[2] for k, v in _KEYS.items()}
    values.update({k: v for k, v in plant_cls.defaults.items()})
    values.update(base_values)
    values.update(overrides)
    for head, entries in dotted.items():
        current = values.get(head)
        if not isinstance(current, dict):
            raise ConfigError(f"--set {head}.{next(iter(entries))}: '{head}' is not a table here")
        values[head] = {**current, **entries}
        overrides.setdefault(head, values[head])
    if values["scenario"] is None:
        values["scenario"] = plant_cls.name
    for key, (check, expect, _) in _KEYS.items():
        value = values.get(key)
        if value is None:
            raise ConfigError(f"{source}: key '{key}' is required ({expect}); the plant "
                              f"'{plant_cls.name}' gives no default")
        origin = override_origin if key in overrides else source
        if not check(value):
            raise ConfigError(f"{origin}: key '{key}': expected {expect}, got {value!r}")

    try:
        plant = plant_cls(**values["plant_params"])
    except ConfigError as exc:
        raise ConfigError(f"{source}: key 'plant_params': {exc}") from exc
    except Exception as exc:                        # a user plant's own __init__ failing
        raise ConfigError(f"{source}: plant '{plant_cls.name}' raised {type(exc).__name__} "
                          f"when built: {exc}") from None
    if not is_builtin_plant(plant_cls):
        plant = guard(plant)                        # read-only arguments, its own errors
    validate_plant_class(plant)
    plant.select_model_kernel(values["model_kernel"])
    x0 = values["x0"]
    if x0 != "measured" and (len(x0) != plant.n or any(isinstance(e, list) for e in x0)):
        raise ConfigError(f"key 'x0': {len(x0)} entries {x0}, expected {plant.n} "
                          f"({', '.join(plant.state_names)})")
    if values["horizon"]:
        period = getattr(plant, "reference_period_s", None)
        if period is None:
            raise ConfigError(f"key 'horizon': the plant '{plant.name}' has no reference period")
        dt = float(values["dt"]) if values["rate"] == 0 else 1.0 / float(values["rate"])
        factor = float(values["horizon"][:-1] or 1.0)
        values["tf"] = round(factor * period / dt) * dt
    if plant.schedule[0] == "t" and values["rate"] != 0:
        values["dt"] = 1.0 / float(values["rate"])      # time-scheduled: the grid is the flight rate
    scenario = Scenario(values=values, plant=plant, source=source, overrides=overrides)
    dt_ns, tf_ns = scenario.dt_ns, scenario.tf_ns
    if tf_ns % dt_ns:
        raise ConfigError(f"keys 'tf'/'dt': dt = {values['dt']} s does not divide tf = "
                          f"{values['tf']} s (in integer nanoseconds: {tf_ns} % {dt_ns} != 0)")
    return scenario


#: Table-valued keys whose entries ``--set TABLE.NAME=VALUE`` may set one at a time.
TABLE_KEYS = ("plant_params", "truth_params", "sensor", "actuator", "consensus", "navigation",
              "process_noise")


def _fold_dotted(overrides: dict[str, Any]) -> dict[str, Any]:
    """``plant_params.mu = 2`` → ``plant_params.__dotted__ = {mu = 2}``, merged later into the
    resolved table (so one entry changes and the others keep their values)."""
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        head, dot, tail = key.partition(".")
        if not dot:
            out[key] = value
        elif head in TABLE_KEYS and tail and "." not in tail:
            out.setdefault(_DOTTED, {}).setdefault(head, {})[tail] = value
        else:
            raise ConfigError(f"--set: unknown key '{key}' (dotted keys: "
                              f"{', '.join(k + '.NAME' for k in TABLE_KEYS)})")
    return out


_DOTTED = "__dotted__"


def _check_keys(values: dict[str, Any], where: str) -> None:
    unknown = [k for k in values if k not in _KEYS]
    if unknown:
        key = unknown[0]
        hint = difflib.get_close_matches(key, list(_KEYS), n=1)
        raise ConfigError(f"{where}: unknown key '{key}'"
                          + (f" (did you mean '{hint[0]}'?)" if hint else "")
                          + f"; known keys: {', '.join(sorted(_KEYS))}")
