"""``thetad certify``: the convergence certificate of a scenario's gain table, its summary,
the region in words and a figure (:mod:`fsw.analysis.certificate`); for a run flown on the θ-D
filter, its filter table's certificate too (:mod:`fsw.analysis.filter_certificate`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from config.scenario import Scenario
from fsw.errors import ConfigError
from fsw.analysis.certificate import Certificate, Envelope, certify, envelope_of, parse_box


def envelope_for(scenario: Scenario, x0: np.ndarray, box_text: str | None,
                 points: int | None) -> Envelope:
    """The envelope: ``--box`` when given, else the scenario's ``envelope`` table, else the
    default box around x0 (:func:`fsw.analysis.certificate.envelope_of`)."""
    names = scenario.plant.state_names
    if box_text and box_text.strip(" ,"):
        box: dict[str, Any] | None = parse_box(box_text, names)
    else:
        box = dict(scenario.cfg.envelope) or None
    return envelope_of(names, x0, box, points)


def certify_scenario(scenario: Scenario, out_dir: Path, box_text: str | None = None,
                     points: int | None = None, progress=None) -> dict[str, Any]:
    """Design the scenario's table, certify it over the envelope, write ``certificate.npz``
    and ``certificate.png`` into ``out_dir``; returns the JSON summary."""
    from config.plan import plan_of
    from sim.engine.boot import design_table, initial_state

    if scenario.cfg.controller != "thetad":
        raise ConfigError(f"certify: controller {scenario.cfg.controller!r} has no series to "
                          f"certify (the certificate is of the θ-D law's)")
    plan = plan_of(scenario)
    x0 = initial_state(plan)                     # sets a context-carrying plant's t = 0 context
    table = design_table(plan, x0)
    envelope = envelope_for(scenario, x0, box_text, points)
    cert = certify(scenario.plant, table, plan.settings, envelope, progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    cert_path, fig_path = out_dir / "certificate.npz", out_dir / "certificate.png"
    cert.save(cert_path)
    x0_k0 = cert.certifies(0, x0)
    summary = {
        "scenario": scenario["scenario"], "controller": "thetad",
        "n_terms": scenario.cfg.n_terms, "d_terms": bool(table.meta["d_terms"]),
        "guard_measure": scenario.cfg.guard_measure, "table_hash": table.content_hash,
        "grid": {"variable": table.meta["schedule"]["variable"],
                 "unit": table.meta["schedule"]["unit"], "rows": table.cycles},
        "envelope": envelope.as_dict(),
        **cert.summary(),
        "x0": {"state": [float(v) for v in x0], "certified_at_row0": x0_k0},
        "axes": axis_intervals(cert, x0),
        "certificate": str(cert_path), "figure": str(plot_certificate(cert, x0, fig_path,
                                                                      scenario["scenario"])),
    }
    if plan.navigation is not None and scenario.cfg.estimator == "thetad":
        summary["filter"] = certify_filter_of(plan, table, envelope, x0, out_dir)
    return summary


def certify_filter_of(plan, table, envelope: Envelope, x0: np.ndarray, out_dir: Path
                      ) -> dict[str, Any]:
    """The θ-D filter's certificate (:mod:`fsw.analysis.filter_certificate`) over the same
    envelope, from the filter table the gain table holds; written to
    ``filter_certificate.npz``. Returns the summary's ``filter`` block."""
    from fsw.analysis.filter_certificate import certify_filter
    from fsw.estimation.filter_table import stored_filter

    nav = plan.navigation
    if nav.disturbance:
        raise ConfigError("certify: the θ-D filter's certificate is over the plant's states; "
                          "with navigation.disturbance its states are more (not built)")
    filter_table, _ = stored_filter(table.meta, table.arrays)
    cert = certify_filter(plan.plant, filter_table, nav.H, nav.V, nav.n_terms, envelope,
                          table.content_hash)
    path = out_dir / "filter_certificate.npz"
    cert.save(path)
    return {"n_terms": nav.n_terms, "guard": nav.guard, "rows": filter_table.rows,
            "h0": float(filter_table.h0), **cert.summary(),
            "x0": {"certified_at_row0": cert.certifies(0, x0)}, "certificate": str(path)}


def _nearest_index(env: Envelope, x: np.ndarray) -> list[int]:
    """Grid index nearest x on every axis (clamped to the box)."""
    return [int(np.argmin(np.abs(axis - v))) for axis, v in zip(env.axes(), x)]


def axis_intervals(cert: Certificate, x0: np.ndarray) -> dict[str, list[list[float]]]:
    """Per varying axis, the intervals where the series converges at every row, the other axes
    at the grid value nearest x0."""
    env = cert.envelope
    every_row = np.all(cert.converged, axis=0).reshape(env.points)
    base = _nearest_index(env, x0)
    out: dict[str, list[list[float]]] = {}
    for i, (name, axis) in enumerate(zip(env.names, env.axes())):
        if env.points[i] == 1:
            continue
        index = list(base)
        index[i] = slice(None)
        line = every_row[tuple(index)]
        runs, start = [], None
        for j, ok in enumerate(list(line) + [False]):
            if ok and start is None:
                start = j
            elif not ok and start is not None:
                runs.append([float(axis[start]), float(axis[j - 1])])
                start = None
        out[name] = runs
    return out


def format_certificate(summary: dict[str, Any]) -> str:
    """The human summary of ``thetad certify``."""
    lines = [f"{summary['scenario']}: θ-D series, {summary['n_terms']} terms, "
             f"{'with' if summary['d_terms'] else 'no'} D terms, ratio test on "
             f"{summary['guard_measure']} sizes, {summary['grid']['rows']} gain rows over "
             f"{summary['grid']['variable']} [{summary['grid']['unit']}]",
             "envelope:"]
    for name, axis in summary["envelope"].items():
        lines.append(f"  {name} = {axis['lo']:.6g} (fixed)" if axis["points"] == 1 else
                     f"  {name} ∈ [{axis['lo']:.6g}, {axis['hi']:.6g}], {axis['points']} points")
    lines.append(f"converged: {_percent(summary['converged_fraction'])} of "
                 f"{summary['pairs']} (row, state) pairs; at every row for "
                 f"{_percent(summary['states_converged_every_row_fraction'])} of states; "
                 f"worst row {summary['worst_row']['row']} "
                 f"({_percent(summary['worst_row']['converged_fraction'])})")
    for name, runs in summary["axes"].items():
        where = ", ".join(f"[{a:.6g}, {b:.6g}]" for a, b in runs)
        lines.append(f"  along {name} (others at x0): " + (
            f"converges at every row on {where}" if runs else "diverges somewhere at every "
            "grid value"))
    if summary.get("nonfinite_pairs"):
        lines.append(f"  {summary['nonfinite_pairs']} pairs not finite (the model is singular "
                     f"somewhere in the box: narrow it with --box or the 'envelope' key)")
    if summary.get("unusable_rows"):
        lines.append(f"  {summary['unusable_rows']} unusable rows (T0 alone there: counted as "
                     f"converged)")
    state = summary["x0"]["certified_at_row0"]
    lines.append("x0: " + {True: "certified at row 0", False: "NOT certified at row 0: the guard "
                           "may truncate the series from the first cycle",
                           None: "outside the envelope"}[state])
    lines.append(f"certificate: {summary['certificate']}  figure: {summary['figure']}")
    flt = summary.get("filter")
    if flt:
        lines.append(f"θ-D filter: {flt['n_terms']} terms, {flt['rows']} filter rows: converged "
                     f"{_percent(flt['converged_fraction'])} of {flt['pairs']} (row, state) "
                     f"pairs; at every row for "
                     f"{_percent(flt['states_converged_every_row_fraction'])} of states"
                     + (f"; {flt['nonfinite_pairs']} pairs not finite"
                        if flt.get("nonfinite_pairs") else "")
                     + "; x0 " + {True: "certified at row 0", False: "NOT certified at row 0",
                                  None: "outside the envelope"}[flt["x0"]["certified_at_row0"]]
                     + f"  ({flt['certificate']})")
    return "\n".join(lines)


def _percent(fraction: float) -> str:
    """A fraction as a percentage that reads 100 % only when it is 1 (99.97 %, not 100.0 %)."""
    text = f"{100 * fraction:.1f}"
    if text == "100.0" and fraction < 1.0:
        text = f"{100 * fraction:.3f}"
    return f"{text} %"


def _telling_axes(frac: np.ndarray, env: Envelope) -> list[int]:
    """The varying axes, those along which convergence changes most first (the spread of the
    converged fraction averaged over the other axes), then in the plant's order."""
    varying = [i for i in range(frac.ndim) if env.points[i] > 1]
    spread = {i: float(np.ptp(frac.mean(axis=tuple(j for j in range(frac.ndim) if j != i))))
              for i in varying}
    return sorted(varying, key=lambda i: (-spread[i], i))


def plot_certificate(cert: Certificate, x0: np.ndarray, path: Path, title: str) -> Path:
    """Left: the fraction of rows at which the series converges over the two widest axes (the
    others at x0), x0 marked. Right: converged or not along the widest axis, row by row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = cert.envelope
    axes_v = env.axes()
    base = _nearest_index(env, x0)
    frac = np.mean(cert.converged, axis=0).reshape(env.points)
    order = _telling_axes(frac, env)
    units = cert.meta.get("state_units") or [""] * len(env.names)

    def label(i: int) -> str:
        return f"{env.names[i]} [{units[i]}]" if units[i] else env.names[i]

    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.6))
    if len(order) >= 2:
        i, j = order[0], order[1]
        index = list(base)
        index[i], index[j] = slice(None), slice(None)
        plane = frac[tuple(index)]
        plane = plane if i < j else plane.T               # rows along axis i
        mesh = left.pcolormesh(axes_v[i], axes_v[j], plane.T, vmin=0.0, vmax=1.0,
                               cmap="RdYlGn", shading="nearest")
        fig.colorbar(mesh, ax=left, label="fraction of gain rows converged")
        left.plot([x0[i]], [x0[j]], "k*", ms=12, label="x0")
        left.set_xlabel(label(i))
        left.set_ylabel(label(j))
        left.legend(loc="upper right")
        left.set_title("series convergence over the envelope")
    elif order:
        i = order[0]
        index = list(base)
        index[i] = slice(None)
        left.plot(axes_v[i], frac[tuple(index)])
        left.set_xlabel(label(i))
        left.set_ylabel("fraction of gain rows converged")
    if order:
        i = order[0]
        index = [slice(None)] + list(base)
        index[1 + i] = slice(None)
        per_row = cert.converged.reshape((cert.rows,) + env.points)[tuple(index)]
        unit = cert.meta.get("schedule", {}).get("unit", "s")
        step = cert.meta.get("grid", {}).get("dt_ns", 1) * 1e-9
        right.pcolormesh(axes_v[i], np.arange(cert.rows) * step, per_row.astype(float),
                         vmin=0.0, vmax=1.0, cmap="RdYlGn", shading="nearest")
        right.set_xlabel(label(i))
        right.set_ylabel(f"gain row [{unit}]")
        right.set_title("converged (green) by row, others at x0")
    fig.suptitle(f"{title}: converged {_percent(cert.converged_fraction())} of (row, state) "
                 f"pairs")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
