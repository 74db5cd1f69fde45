"""Rerun recordings (.rrd) of a run, from plain arrays, with a default blueprint.

Timelines: ``cycle`` (sequence = the cycle number) and ``sim_time`` (exact integer-ns durations).
Data are sent as columns (``send_columns``): no wall-clock timeline is added to the file.
Entity paths mirror the data: ``state/<name>``, ``command/<name>``, ``error/<name>``,
``timing/step_us``; optional static 2-D line plots (``plots/<name>``, e.g. the RLV's altitude over
downrange) and 3-D trajectories (``orbits/<body>``, with the body's moving point).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np


@dataclass
class RecordingData:
    """What a recording holds: per-cycle series and optional static plots/trajectories."""

    cycles: np.ndarray                                      # (K,) int
    sim_time_ns: np.ndarray                                 # (K,) int
    series: dict[str, dict[str, np.ndarray]]                # group -> name -> (K,)
    plots_2d: dict[str, np.ndarray] = field(default_factory=dict)      # name -> (P, 2)
    trajectories_3d: dict[str, np.ndarray] = field(default_factory=dict)  # body -> (K, 3)


def _blueprint(data: RecordingData):
    import rerun.blueprint as rrb

    views = [rrb.TimeSeriesView(origin=f"/{group}", name=group) for group in data.series]
    extra = []
    if data.plots_2d:
        extra.append(rrb.Spatial2DView(origin="/plots", name="trajectory"))
    if data.trajectories_3d:
        extra.append(rrb.Spatial3DView(origin="/orbits", name="orbits"))
    return rrb.Blueprint(rrb.Horizontal(rrb.Grid(*views), *extra) if extra else rrb.Grid(*views),
                         collapse_panels=True)


def write_rrd(path: str | os.PathLike[str], data: RecordingData, application_id: str = "thetad",
              recording_id: str | None = None) -> None:
    """Write ``data`` to an .rrd file at ``path`` with the default blueprint."""
    import rerun as rr

    rec = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
    rec.save(str(path), default_blueprint=_blueprint(data))
    indexes = [rr.TimeColumn("cycle", sequence=np.asarray(data.cycles, dtype=np.int64)),
               rr.TimeColumn("sim_time", duration=np.asarray(data.sim_time_ns, dtype=np.int64)
                             .astype("timedelta64[ns]"))]
    for group, named in data.series.items():
        for name, values in named.items():
            rec.send_columns(f"{group}/{name}", indexes=indexes,
                             columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))
    for name, xy in data.plots_2d.items():
        rec.log(f"plots/{name}", rr.LineStrips2D([np.asarray(xy, dtype=float)]), static=True)
    for body, xyz in data.trajectories_3d.items():
        xyz = np.asarray(xyz, dtype=float)
        rec.log(f"orbits/{body}/path", rr.LineStrips3D([xyz]), static=True)
        rec.send_columns(f"orbits/{body}/now", indexes=indexes,
                         columns=rr.Points3D.columns(positions=xyz).partition([1] * len(xyz)))
    rec.flush()
    rec.disconnect()
