"""Rerun rows of a run (:mod:`telemetry.rerun_sink`): one layout for saved, live and replayed runs.

A row is ``[truth state…, command…, step time (µs), flight-model state…, ‖θⁿTn‖ per term…,
each term's share of each command…, (relative motion…), (estimator…)]``; the flight-model group
is present only when the truth's state is not the flight model's (RLV, J2), the term groups
only for a law with several terms, the estimator's only for a run flown on an estimator whose
states the truth holds by name (the RLV, the plant truths; not the J2 formation's ECI truth):
per state the estimation error x̂ − x with its ±3σ, the innovation, and the NEES over those
states with the 95 % band of χ²(n).

Views (the blueprint, :func:`telemetry.rerun_sink.blueprint`): one time series per physical
group — the names of one entity group sharing a unit — titled with the unit, so that quantities
of different size and unit are never on one axis (the RLV's v in ft/s, h in ft, γ and α in rad).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from telemetry.rerun_sink import Layout

#: entity group → what its view titles call it
GROUP_TITLES = {"state": "truth", "command": "command", "model": "flight model",
                "error": "tracking error ‖ρ − ρ_d‖",
                "docking": "docking error ‖r_i − r_leader‖",
                "timing": "control step", "terms_norm": "θ-D term size ‖θⁿTn‖_F",
                "terms_share": "θ-D terms' shares of the command",
                "innovation": "innovation y − Hx̂⁻"}


def layout_for(truth_names: Sequence[str], control_names: Sequence[str],
               model_names: Sequence[str], units: Mapping[str, Mapping[str, str]] | None = None,
               n_terms: int = 0, relative_unit: str | None = None,
               goal: Mapping | None = None, docking: Sequence[str] = (),
               central_radius: float | None = None, estimated: Sequence[str] = ()) -> Layout:
    """The layout of rows for these names (``model_names`` empty: no model group). ``units``:
    ``{"truth_state" | "control" | "state": {name: unit}}`` (a log's ``run.units``); ``n_terms``
    > 1 adds the θ-D terms' norms and shares; ``relative_unit`` (a tracking plant's position
    unit, e.g. "km") adds the relative position and its reference (3-D, the seed's Fig. 4.26)
    and the position-error norm (in m when the unit is km, the seed's Figs. 4.27–4.29). ``goal``
    (a truth's ``goal_limits``: ``{"at": {"X": X_f}, "bands": {name: [lo, hi]}}``) makes the
    variable it is given at a timeline of its own (the RLV: ``downrange_ft``, the default one, so
    every view is over downrange as the seed's Figures 3.2–3.5) and draws the bands there.
    ``docking`` (a formation's followers) adds each one's distance to the leader (the last
    columns, in the position unit). ``central_radius``: the central body drawn to scale in the
    orbits' view (the Earth's radius in km for an ECI formation). ``estimated``: the states of
    the estimator's that the rows show (:class:`RunRows`), in the truth's state units."""
    truth_names, control_names = list(truth_names), list(control_names)
    series, col = _plant_series(truth_names, control_names, model_names)
    unit_of = _plant_units(units or {})
    if n_terms > 1:
        col = _add_terms(series, unit_of, col, n_terms, control_names)
    relative = None
    if relative_unit is not None:
        relative = (col, col + 3)
        col = _add_tracking_error(series, unit_of, col, relative_unit)
    if docking:
        _add_docking(series, unit_of, col, docking)
    if estimated:
        col = _add_estimation(series, unit_of, col, estimated)
    plots = _plots_2d(truth_names)
    bodies = _bodies(truth_names)
    views = _views(series, unit_of, tuple(bodies))
    downrange, bands = None, {}
    if goal and "X" in goal.get("at", {}) and "X" in truth_names:
        downrange = truth_names.index("X")
        bands = _goal_bands(goal, truth_names)
        views = _with_bands(_over_downrange(views), bands)
    return Layout(series, plots, bodies, views=views, relative=relative, downrange=downrange,
                  bands=bands, central_radius=central_radius if bodies else None)


def _plant_series(truth_names: list[str], control_names: list[str],
                  model_names: Sequence[str]) -> tuple[dict[str, dict[str, int]], int]:
    """(group → name → column, the first column after them) of the groups every row has: the
    truth's state, the command, the step time (µs), and the flight model's state when given."""
    nt, nu = len(truth_names), len(control_names)
    series = {"state": {n: i for i, n in enumerate(truth_names)},
              "command": {n: nt + i for i, n in enumerate(control_names)},
              "timing": {"step_us": nt + nu}}
    col = nt + nu + 1
    if model_names:
        series["model"] = {n: col + i for i, n in enumerate(model_names)}
        col += len(model_names)
    return series, col


def _plant_units(units: Mapping[str, Mapping[str, str]]) -> dict[str, dict[str, str]]:
    """group → name → unit of the groups every row has, from a log's ``run.units`` (a name it
    does not give has no unit); the step time in µs."""
    return {"state": dict(units.get("truth_state", {})),
            "command": dict(units.get("control", {})),
            "model": dict(units.get("state", {})), "timing": {"step_us": "µs"}}


def _add_terms(series: dict[str, dict[str, int]], unit_of: dict[str, dict[str, str]], col: int,
               n_terms: int, control_names: list[str]) -> int:
    """Adds the θ-D terms' norms ``T<i>`` and each term's share of each command ``T<i>/<u>`` (in
    the command's unit) from column ``col``; returns the first column after them."""
    nu = len(control_names)
    series["terms_norm"] = {f"T{i}": col + i for i in range(n_terms)}
    col += n_terms
    series["terms_share"] = {f"T{i}/{u}": col + i * nu + j for i in range(n_terms)
                             for j, u in enumerate(control_names)}
    unit_of["terms_share"] = {f"T{i}/{u}": unit_of["command"].get(u, "")
                              for i in range(n_terms) for u in control_names}
    return col + n_terms * nu


def _add_tracking_error(series: dict[str, dict[str, int]], unit_of: dict[str, dict[str, str]],
                        col: int, relative_unit: str) -> int:
    """Adds the position-error norm ‖ρ − ρ_d‖ (in m when the position unit is km), the column
    after the relative position ρ and its reference ρ_d at ``col`` (3 each); returns the first
    column after the seven."""
    series["error"] = {"position": col + 6}
    unit_of["error"] = {"position": "m" if relative_unit == "km" else relative_unit}
    return col + 7


def _add_docking(series: dict[str, dict[str, int]], unit_of: dict[str, dict[str, str]], col: int,
                 docking: Sequence[str]) -> None:
    """Adds each follower's distance to the leader from column ``col``, in the unit of the first
    follower's position."""
    series["docking"] = {f: col + i for i, f in enumerate(docking)}
    position_unit = unit_of["state"].get(f"{docking[0]}/rx", "")
    unit_of["docking"] = {f: position_unit for f in docking}


def _add_estimation(series: dict[str, dict[str, int]], unit_of: dict[str, dict[str, str]],
                    col: int, names: Sequence[str]) -> int:
    """Adds, from column ``col``, per estimated state its error x̂ − x, its +3σ and −3σ, its
    innovation (in the state's unit), then the NEES and its band's low and high; returns the
    first column after them."""
    n = len(names)
    state_units = unit_of["state"]
    series["estimate_error"] = {name: col + i for i, name in enumerate(names)}
    series["estimate_bound"] = {f"{name}/{side}": col + n * (1 + j) + i
                                for i, name in enumerate(names)
                                for j, side in enumerate(("high", "low"))}
    series["innovation"] = {name: col + 3 * n + i for i, name in enumerate(names)}
    series["nees"] = {"nees": col + 4 * n, "low": col + 4 * n + 1, "high": col + 4 * n + 2}
    unit_of["estimate_error"] = {name: state_units.get(name, "") for name in names}
    unit_of["innovation"] = dict(unit_of["estimate_error"])
    return col + 4 * n + 3


def _plots_2d(truth_names: list[str]) -> dict[str, tuple[int, int]]:
    """The altitude over downrange (columns of X and h) when the truth has both, else none."""
    if "X" in truth_names and "h" in truth_names:
        return {"altitude_over_downrange": (truth_names.index("X"), truth_names.index("h"))}
    return {}


def _bodies(truth_names: list[str]) -> dict[str, int]:
    """body → column of its x position: the chief and deputy of an orbit pair (``chief_rx``),
    then each vehicle of a formation (``<vehicle>/rx``)."""
    bodies = {b: truth_names.index(f"{b}_rx") for b in ("chief", "deputy")
              if f"{b}_rx" in truth_names}
    bodies.update({name[:-3]: i for i, name in enumerate(truth_names)    # formation vehicles
                   if name.endswith("/rx")})
    return bodies


def _goal_bands(goal: Mapping, truth_names: list[str]) -> dict[str, tuple[tuple, float]]:
    """state name → ((low, high), the downrange X_f where the band applies) of the goal's bands
    on states the truth has."""
    return {name: (tuple(band), float(goal["at"]["X"]))
            for name, band in goal.get("bands", {}).items() if name in truth_names}


def _over_downrange(views: tuple[tuple[str, tuple[str, ...]], ...]
                    ) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The views without the downrange X, which is their timeline (out of their paths and
    titles)."""
    return tuple((title.replace(", X [", " [").replace("h, X", "h"),
                  tuple(p for p in paths if p != "/state/X")) for title, paths in views)


def _with_bands(views: tuple[tuple[str, tuple[str, ...]], ...],
                bands: Mapping[str, object]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The views with a banded state titled so and given the band's low and high paths."""
    return tuple((_band_title(title, paths, bands), paths + _band_paths(paths, bands))
                 for title, paths in views)


def _band_title(title: str, paths: tuple[str, ...], bands: Mapping[str, object]) -> str:
    """A view's title, naming the touchdown band when it shows a banded state."""
    shows_band = any(p == f"/state/{n}" for n in bands for p in paths)
    return f"{title} with the touchdown band" if shows_band else title


def _band_paths(paths: tuple[str, ...], bands: Mapping[str, object]) -> tuple[str, ...]:
    """The goal's low and high paths of each banded state a view shows."""
    return tuple(f"/goal/{n}/{side}" for n in bands if f"/state/{n}" in paths
                 for side in ("low", "high"))


def _views(series: dict[str, dict[str, int]], unit_of: dict[str, dict[str, str]],
           bodies: tuple[str, ...] = ()) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """(title, entity paths) per physical group, in the order of the groups and names; the
    states of different bodies (chief, deputy) in views of their own."""
    views = []
    for group, named in series.items():
        if group == "error":
            views.append(_error_view(unit_of))
        elif group == "estimate_error":          # each state's error inside its ±3σ
            views.extend(_estimate_views(named, unit_of))
        elif group == "estimate_bound":          # (in the error's views)
            continue
        elif group == "nees":
            views.append((f"NEES over {len(series['estimate_error'])} states, with the 95 % band "
                          f"of χ²({len(series['estimate_error'])})",
                          ("/nees/nees", "/nees/low", "/nees/high")))
        elif group == "terms_share":             # one view per command: the terms side by side
            views.extend(_share_views(named, unit_of))
        else:
            views.extend(_unit_views(group, named, unit_of.get(group, {}), bodies))
    return tuple(views)


def _error_view(unit_of: dict[str, dict[str, str]]) -> tuple[str, tuple[str, ...]]:
    """The view of the position-error norm, titled with its unit."""
    unit = unit_of["error"]["position"]
    return f"{GROUP_TITLES['error']} [{unit}]", ("/error/position",)


def _estimate_views(named: Mapping[str, int], unit_of: dict[str, dict[str, str]]
                    ) -> list[tuple[str, tuple[str, ...]]]:
    """One view per estimated state: its error x̂ − x between its +3σ and −3σ, titled with the
    state and its unit."""
    views = []
    for name in named:
        unit = unit_of["estimate_error"].get(name, "")
        views.append((f"estimation error {name}" + (f" [{unit}]" if unit else "") + ", ±3σ",
                      (f"/estimate_error/{name}", f"/estimate_bound/{name}/high",
                       f"/estimate_bound/{name}/low")))
    return views


def _share_views(named: Mapping[str, int], unit_of: dict[str, dict[str, str]]
                 ) -> list[tuple[str, tuple[str, ...]]]:
    """One view per command of the terms' shares ``T<i>/<command>``, titled with the command and
    its unit."""
    by_command: dict[str, list[str]] = {}
    for name in named:
        by_command.setdefault(name.split("/", 1)[1], []).append(name)
    views = []
    for command, names in by_command.items():
        unit = unit_of["terms_share"].get(names[0], "")
        views.append((f"{GROUP_TITLES['terms_share']}: {command}" + (f" [{unit}]" if unit else ""),
                      tuple(f"/terms_share/{n}" for n in names)))
    return views


def _unit_views(group: str, named: Mapping[str, int], units: Mapping[str, str],
                bodies: tuple[str, ...]) -> list[tuple[str, tuple[str, ...]]]:
    """One view per body and unit of a group's names, titled with the names (their count past
    four) and the unit."""
    views = []
    for names in _by_body_and_unit(named, units, bodies).values():
        unit = units.get(names[0], "")
        label = ", ".join(names) if len(names) <= 4 else f"{len(names)} signals"
        title = f"{GROUP_TITLES.get(group, group)}: {label}" + (f" [{unit}]" if unit else "")
        views.append((title, tuple(f"/{group}/{n}" for n in names)))
    return views


def _by_body_and_unit(named: Mapping[str, int], units: Mapping[str, str],
                      bodies: tuple[str, ...]) -> dict[str, list[str]]:
    """"<body> <unit>" (or the unit alone, for a name of no body) → the names, in their order."""
    by_unit: dict[str, list[str]] = {}
    for name in named:
        body = next((b for b in bodies if name.startswith(f"{b}_")), "")
        unit = units.get(name, "")
        by_unit.setdefault(f"{body} {unit}".strip() if body else unit, []).append(name)
    return by_unit


def model_names_of(model_names: Sequence[str], truth_names: Sequence[str]) -> tuple[str, ...]:
    """The flight-model names to show, or () when they are the truth's."""
    return () if tuple(model_names) == tuple(truth_names) else tuple(model_names)


def row_of(truth_state: np.ndarray, u: np.ndarray, step_ns: int, x_model: np.ndarray | None,
           n_model: int, term_norms: np.ndarray | None = None,
           contributions: np.ndarray | None = None,
           relative: np.ndarray | None = None) -> np.ndarray:
    """One cycle's row (``x_model`` truncated to the model's ``n_model`` states; the terms'
    norms (n_terms,) and shares (n_terms, m) when the layout has them; ``relative`` = [ρ (3),
    ρ_d (3), ‖ρ − ρ_d‖ in the error unit] for a tracking plant's layout)."""
    parts = [np.asarray(truth_state, dtype=float), np.asarray(u, dtype=float), [step_ns / 1e3]]
    if n_model:
        parts.append(np.asarray(x_model, dtype=float)[:n_model])
    if term_norms is not None:
        parts.append(np.asarray(term_norms, dtype=float))
        parts.append(np.asarray(contributions, dtype=float).reshape(-1))
    if relative is not None:
        parts.append(np.asarray(relative, dtype=float))
    return np.concatenate(parts)


def cycle_events(cycles: Sequence[int], t_ns: Sequence[int], guards: Sequence[str],
                 step_events: Sequence[str]) -> list[tuple[int, int, str, str]]:
    """The per-cycle events a developer of the law looks for, as (cycle, t ns, level, text):
    every change of the guard's code (``truncated``, ``unusable``, … and back to ``none``) and
    every cycle whose step was not a plain one (a budget slip, a degraded or held step)."""
    watch, out = CycleEvents(), []
    for k, t, guard, event in zip(cycles, t_ns, guards, step_events):
        out += watch.of(k, t, guard, event)
    return out


class CycleEvents:
    """:func:`cycle_events` one cycle at a time (a live stream's): it keeps the guard's last
    code."""

    def __init__(self) -> None:
        self.previous = "none"

    def of(self, k: int, t_ns: int, guard: str, event: str) -> list[tuple[int, int, str, str]]:
        """The events of cycle ``k`` (time ``t_ns``, guard code ``guard``, step event
        ``event``)."""
        out = []
        if guard != self.previous:
            level = "INFO" if guard == "none" else "WARN"
            out.append((int(k), int(t_ns), level, f"guard: {self.previous} → {guard}"))
            self.previous = guard
        if event and event != "none":
            out.append((int(k), int(t_ns), "WARN", f"step: {event}"))
        return out


def relative_unit_of(plant) -> str | None:
    """The position unit of a tracking plant (one with a ``reference(t)`` trajectory whose
    measurement is not its state, the J2 formation: "km"), else None."""
    if callable(getattr(plant, "reference", None)) and getattr(plant, "measurement_size", None):
        return plant.state_units[0]
    return None


def display_parts(plant, x_measured, t_s: float, relative_unit: str | None):
    """(the flight-model state to show, the relative-motion part of the row or None), from a
    plant object (its ``model_state``, ``reference``; duck-typed: this module imports nothing of
    the flight software)."""
    model = plant.model_state(x_measured, t_s)
    if relative_unit is None:
        return model, None
    rho = np.asarray(x_measured[:3], dtype=float)
    rho_d = np.asarray(plant.reference(t_s)[:3], dtype=float)
    scale = 1e3 if relative_unit == "km" else 1.0
    return model, np.concatenate([rho, rho_d, [float(np.linalg.norm(rho - rho_d)) * scale]])


class RunRows:
    """One vehicle's Rerun rows, the one source for a live run, its saved recording and its
    replay from the log: the layout (:func:`layout_for`) and each cycle's row (:func:`row_of`),
    from the same inputs whichever side has them (the engine's cycle, or the logged messages).

    ``plant`` is duck-typed (its state and control names, ``model_state``, ``reference``);
    ``units`` maps ``truth_state``, ``control`` and ``state`` to name → unit; ``n_terms`` is how
    many θ-D terms the rows show (1: none); ``goal`` the truth's goal bands, or None;
    ``central_radius`` the central body's radius (km) for an orbit view, or None."""

    def __init__(self, plant, truth_names: Sequence[str],
                 units: Mapping[str, Mapping[str, str]] | None, n_terms: int,
                 goal: Mapping | None = None, central_radius: float | None = None,
                 estimate_names: Sequence[str] = ()) -> None:
        self.plant = plant
        model = model_names_of(plant.state_names, truth_names)
        self.n_model, self.n_terms = len(model), n_terms
        self.relative = relative_unit_of(plant) if model else None
        shown = [n for n in estimate_names if n in truth_names]
        #: (the estimate's indices, the truth state's) of the estimated states the rows show
        self.estimated = ([list(estimate_names).index(n) for n in shown],
                          [list(truth_names).index(n) for n in shown])
        self._nees_band = _chi2_band(len(shown)) if shown else None
        self.layout = layout_for(truth_names, plant.control_names, model, units, n_terms,
                                 self.relative, goal, central_radius=central_radius,
                                 estimated=shown)

    @property
    def shows_estimate(self) -> bool:
        """Whether the rows have the estimator's group (then :meth:`row` takes ``estimate``)."""
        return self._nees_band is not None

    def row(self, truth_state, u, step_ns: float, x_measured, t_s: float,
            term_norms=None, contributions=None, estimate=None) -> np.ndarray:
        """The row of one cycle: the truth's state, the command ``u``, the step's time (ns),
        the frame's measured values at ``t_s`` (s) for the flight-model group, the terms'
        norms (n_terms,) and shares (n_terms, m) when the rows show them, and when they show
        the estimator's group, ``estimate`` = (x̂, P, innovation) in the estimate's order
        (None: the cycle has none, its columns NaN)."""
        model, relative = (display_parts(self.plant, x_measured, t_s, self.relative)
                           if self.n_model else (None, None))
        terms = (term_norms, contributions) if self.n_terms > 1 else (None, None)
        out = row_of(truth_state, u, step_ns, model, self.n_model, *terms, relative)
        if self._nees_band is None:
            return out
        return np.concatenate([out, self._estimate_part(truth_state, estimate)])

    def _estimate_part(self, truth_state, estimate) -> np.ndarray:
        """[x̂ − x, +3σ, −3σ, innovation (per state), NEES, band low, band high]."""
        mine, theirs = self.estimated
        n = len(mine)
        low, high = self._nees_band
        if estimate is None:
            return np.concatenate([np.full(4 * n + 1, np.nan), [low, high]])
        x_hat, P, innovation = estimate
        P = np.asarray(P, dtype=float)[np.ix_(mine, mine)]
        error = (np.asarray(x_hat, dtype=float)[mine]
                 - np.asarray(truth_state, dtype=float)[theirs])
        bound = 3.0 * np.sqrt(np.clip(np.diag(P), 0.0, None))
        try:
            nees = float(error @ np.linalg.solve(P, error))
        except np.linalg.LinAlgError:
            nees = float("nan")
        return np.concatenate([error, bound, -bound,
                               np.asarray(innovation, dtype=float)[mine], [nees, low, high]])


def _chi2_band(dof: int) -> tuple[float, float]:
    """The two-sided 95 % band of χ²(dof)."""
    from scipy import stats

    return float(stats.chi2.ppf(0.025, dof)), float(stats.chi2.ppf(0.975, dof))
