"""Where the θ-D series converges: a design-time certificate over a state envelope and every
gain row (docs/method.md, "Convergence certificate").

At gain row k and flight-model state x the law's series T0, θT1, θ²T2, … is built from row k's
T0, Lyapunov factor and D terms and from ΔA(x), Δg(x) (:mod:`fsw.laws.thetad`). The runtime
guard truncates it at the first term whose size is not below the previous one's (the ratio test
on ‖θⁱ Ti‖_F, or on the terms' shares of u under ``guard_measure = "control"``). The
certificate applies that same test, on the design's own terms, at every row and at every point
of a grid over a box of states (the envelope):

* **converged** at (k, x): every term's size is at most its predecessor's (the guard would use
  the whole series there);
* **ratio** at (k, x): the largest ratio of consecutive sizes (≤ 1 where converged; inf where a
  term is not finite).

A row the design marked unusable runs T0 alone (no series, no guard trip): it counts as
converged, with a nan ratio, and the summary counts such rows (``unusable_rows``).

A state between grid points is **certified** at row k when all corners of its grid cell are
converged there (:meth:`Certificate.certifies`): what the flight software checks when the guard
trips, so that a trip inside the certified region is reported as an event.

Flight-side: it reads only the plant's model and the gain table. Continuous tables only (the
discrete law's series is evaluated on sampled matrices the batched law does not build).
"""

from __future__ import annotations

import itertools
import json
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from fsw.errors import ConfigError
from fsw.gains.table import GainTable
from fsw.laws.thetad import ThetaDSettings
from fsw.plant import A_batch, B_batch, Plant, held_context_of, reference_context_of
from fsw.rk4 import rk4_step

#: Grid points aimed at over the envelope when none are given: per varying axis TARGET_POINTS^(1/d)
#: rounded, and down to an odd count (so the box's centre is a grid point): 2-D 49², 4-D 7⁴,
#: 6-D 3⁶; at least 3.
TARGET_POINTS = 2500
#: RK4 steps per gain row when a plant's context (the J2 chief) is predicted along the rows.
CONTEXT_SUBSTEPS = 4
#: Largest (row, state) count certified at once: the verdicts and margins take 5 bytes a pair
MAX_PAIRS = 400_000_000
FORMAT = "thetad-certificate-1"


@dataclass(frozen=True)
class Envelope:
    """A box of flight-model states and its grid.

    Attributes
    ----------
    names : tuple of str
        State names, one per axis (the plant's order).
    lo, hi : (n,) arrays
        Bounds per axis, state units; lo == hi for an axis held fixed.
    points : tuple of int
        Grid points per axis (1 for a fixed axis).
    """

    names: tuple[str, ...]
    lo: np.ndarray
    hi: np.ndarray
    points: tuple[int, ...]

    def axes(self) -> list[np.ndarray]:
        """The grid values of each axis."""
        return [np.linspace(a, b, p) for a, b, p in zip(self.lo, self.hi, self.points)]

    def grid(self) -> np.ndarray:
        """Every grid state, (G, n), the last axis varying fastest."""
        mesh = np.meshgrid(*self.axes(), indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=1)

    @property
    def size(self) -> int:
        return int(np.prod(self.points))

    def as_dict(self) -> dict[str, Any]:
        return {name: {"lo": float(a), "hi": float(b), "points": int(p)}
                for name, a, b, p in zip(self.names, self.lo, self.hi, self.points)}


def parse_box(text: str, names: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``"x1=-10:10,x2=-5:5"`` → {"x1": (-10, 10), "x2": (-5, 5)}.

    Raises
    ------
    ConfigError
        Naming the bad entry: an unknown state, a missing ``lo:hi`` or lo > hi.
    """
    box: dict[str, tuple[float, float]] = {}
    for entry in filter(None, (e.strip() for e in text.split(","))):
        name, sep, span = entry.partition("=")
        name = name.strip()
        if not sep or name not in names:
            raise ConfigError(f"--box entry {entry!r}: expected NAME=LO:HI with NAME one of "
                              f"{list(names)}")
        lo, sep, hi = span.partition(":")
        try:
            bounds = (float(lo), float(hi if sep else lo))
        except ValueError:
            raise ConfigError(f"--box entry {entry!r}: LO:HI must be numbers") from None
        if not all(np.isfinite(bounds)) or bounds[0] > bounds[1]:
            raise ConfigError(f"--box entry {entry!r}: expected finite LO <= HI")
        box[name] = bounds
    return box


def envelope_of(names: Sequence[str], x0: np.ndarray, box: dict[str, Any] | None,
                points: int | None = None) -> Envelope:
    """The envelope to certify.

    ``box`` maps state names to (lo, hi) (a scenario's ``envelope`` table or ``--box``); axes it
    does not name are held at x0. Without a box: [−|x0_i|, |x0_i|] on every axis (the
    regulator's states between the start and the target 0, mirrored), an axis with x0_i = 0
    held at 0. ``points`` per varying axis (default from :data:`TARGET_POINTS`).
    """
    x0 = np.asarray(x0, dtype=float)
    if box is None:
        lo, hi = -np.abs(x0), np.abs(x0)
    else:
        lo, hi = x0.copy(), x0.copy()
        for name, bounds in box.items():
            if name not in names:
                raise ConfigError(f"key 'envelope': unknown state {name!r}; states: {list(names)}")
            try:
                a, b = (float(v) for v in bounds)
            except (TypeError, ValueError):
                raise ConfigError(f"key 'envelope': {name} = {bounds!r}, expected [lo, hi]") from None
            if not (np.isfinite(a) and np.isfinite(b) and a <= b):
                raise ConfigError(f"key 'envelope': {name} = {bounds!r}, expected finite lo <= hi")
            i = list(names).index(name)
            lo[i], hi[i] = a, b
    varying = int(np.count_nonzero(hi > lo))
    if points is None:
        guess = int(round(TARGET_POINTS ** (1.0 / max(varying, 1))))
        points = max(3, guess if guess % 2 else guess - 1)
    if points < 2:
        raise ConfigError(f"--points {points}: expected an integer >= 2")
    lo, hi = lo + 0.0, hi + 0.0                    # no −0 bounds
    return Envelope(tuple(names), lo, hi, tuple(int(points) if b > a else 1 for a, b in zip(lo, hi)))


@dataclass
class Certificate:
    """The convergence certificate of one gain table over one envelope.

    Attributes
    ----------
    envelope : Envelope
    converged : (K, G) bool
        Row k, grid point g: the series passes the guard's ratio test.
    ratio : (K, G) float32
        The largest ratio of consecutive term sizes.
    table_hash : str
        The gain table it was computed for.
    meta : dict
        ``n_terms``, ``theta``, ``guard_measure``, ``schedule`` and the rows' grid.
    """

    envelope: Envelope
    converged: np.ndarray
    ratio: np.ndarray
    table_hash: str
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def rows(self) -> int:
        return int(self.converged.shape[0])

    def converged_fraction(self) -> float:
        """Fraction of (row, grid state) pairs where the series converges."""
        return float(np.mean(self.converged)) if self.converged.size else 1.0

    def summary(self) -> dict[str, Any]:
        """What ``thetad certify --json`` reports about the region."""
        every_row = np.all(self.converged, axis=0)
        per_row = np.mean(self.converged, axis=1)
        worst = int(np.argmin(per_row)) if per_row.size else 0
        finite = self.ratio[np.isfinite(self.ratio)]
        return {
            "converged_fraction": self.converged_fraction(),
            "states_converged_every_row_fraction": float(np.mean(every_row)),
            "row0_converged_fraction": float(np.mean(self.converged[0])) if self.rows else 1.0,
            "worst_row": {"row": worst, "converged_fraction": float(per_row[worst])
                          if per_row.size else 1.0},
            "ratio_max_finite": float(finite.max()) if finite.size else None,
            "pairs": int(self.converged.size), "rows": self.rows, "points": self.envelope.size,
            "unusable_rows": int(np.count_nonzero(np.all(np.isnan(self.ratio), axis=1)))
            if self.ratio.size else 0,
            "nonfinite_pairs": int(np.count_nonzero(np.isinf(self.ratio))),
        }

    def certifies(self, k: int, x: np.ndarray) -> bool | None:
        """Whether state ``x`` at row ``k`` lies in the certified region: every corner of its
        grid cell converged at row k (a state on a grid line or node uses only the nodes it
        lies on). None when x is outside the envelope (a fixed axis included: x must be at
        its value) or k outside the rows: the certificate says nothing there."""
        env = self.envelope
        if not 0 <= k < self.rows:
            return None
        corner_sets = []
        for i, axis in enumerate(self._axes()):
            v = float(x[i])
            if env.points[i] == 1:
                if abs(v - axis[0]) > 1e-12 * max(1.0, abs(axis[0])):
                    return None
                corner_sets.append((0,))
                continue
            if not axis[0] <= v <= axis[-1]:
                return None
            j = int(np.clip(np.searchsorted(axis, v, side="right") - 1, 0, axis.size - 2))
            corner_sets.append((j,) if v == axis[j] else (j + 1,) if v == axis[j + 1]
                               else (j, j + 1))
        for corner in itertools.product(*corner_sets):
            if not self.converged[k, np.ravel_multi_index(corner, env.points)]:
                return False
        return True

    def _axes(self) -> list[np.ndarray]:
        """The envelope's grid values, computed once (the flight software looks them up at
        every guard trip)."""
        axes = getattr(self, "_axes_cache", None)
        if axes is None:
            axes = self.envelope.axes()
            self._axes_cache = axes
        return axes

    def save(self, path) -> None:
        """Write to an .npz file (arrays, and the envelope and meta as JSON)."""
        env = self.envelope
        header = {"format": FORMAT, "table_hash": self.table_hash, "meta": self.meta,
                  "names": list(env.names), "points": list(env.points)}
        with open(path, "wb") as fh:
            np.savez_compressed(fh, header=np.array(json.dumps(header)), lo=env.lo, hi=env.hi,
                                converged=self.converged, ratio=self.ratio)

    @classmethod
    def load(cls, path) -> "Certificate":
        """Read a file written by :meth:`save`.

        Raises
        ------
        ConfigError
            When the file is missing, is not a certificate or is inconsistent.
        """
        where = f"key 'certificate': {str(path)!r}"
        try:
            with np.load(path, allow_pickle=False) as data:
                header = json.loads(str(data["header"]))
                arrays = {k: data[k] for k in ("lo", "hi", "converged", "ratio")}
            if not isinstance(header, dict) or header.get("format") != FORMAT:
                raise ValueError(f"not a {FORMAT} file")
            names = tuple(str(n) for n in header["names"])
            points = tuple(int(p) for p in header["points"])
            env = Envelope(names, np.asarray(arrays["lo"], float), np.asarray(arrays["hi"], float),
                           points)
            converged = np.asarray(arrays["converged"], dtype=bool)
            if (len(names) != env.lo.size or env.lo.shape != env.hi.shape
                    or converged.ndim != 2 or converged.shape[1] != env.size
                    or arrays["ratio"].shape != converged.shape):
                raise ValueError("its arrays do not match its envelope")
            return cls(env, converged, arrays["ratio"], str(header["table_hash"]),
                       dict(header.get("meta", {})))
        except Exception as exc:          # any unreadable or inconsistent file: one line
            raise ConfigError(f"{where}: cannot read it as a convergence certificate "
                              f"({type(exc).__name__}: {exc})") from None

    def check_against(self, names: tuple[str, ...], rows: int, settings: ThetaDSettings,
                      table_hash: str) -> None:
        """Refuse a certificate made for another table, another state vector or other
        series settings than the run's.

        Raises
        ------
        ConfigError
            Naming what differs.
        """
        if self.table_hash != table_hash:
            raise ConfigError(f"key 'certificate': it certifies gain table "
                              f"{self.table_hash[:12]}…, the flight software boots "
                              f"{table_hash[:12]}… (run 'thetad certify' on this scenario again)")
        if tuple(self.envelope.names) != tuple(names) or self.rows != rows:
            raise ConfigError(f"key 'certificate': made for states {list(self.envelope.names)} "
                              f"over {self.rows} rows, the run has {list(names)} over {rows}")
        for key, value in (("n_terms", settings.n_terms), ("theta", float(settings.theta)),
                           ("guard_measure", settings.guard_measure)):
            if self.meta.get(key) != value:
                raise ConfigError(f"key 'certificate': made with {key} = "
                                  f"{self.meta.get(key)!r}, the run has {value!r}")


def predicted_contexts(plant: Plant, t_rows: np.ndarray) -> Iterator[np.ndarray | None]:
    """The plant's context (:meth:`~fsw.plant.ReferenceModel.reference_context`) at each row time,
    predicted from the current one with its :meth:`~fsw.plant.ReferenceModel.reference_dynamics` rate
    (RK4, :data:`CONTEXT_SUBSTEPS` per row); None at every row for a plant without one."""
    z = reference_context_of(plant)
    if z is None:
        for _ in t_rows:
            yield None
        return
    z = np.asarray(z, dtype=float).copy()
    t_prev = 0.0

    def rate(t: float, zz: np.ndarray) -> np.ndarray:
        return np.asarray(plant.reference_dynamics(t, zz)[3], dtype=float)

    for t in t_rows:
        h = (float(t) - t_prev) / CONTEXT_SUBSTEPS
        for i in range(CONTEXT_SUBSTEPS if h else 0):
            z = rk4_step(rate, t_prev + i * h, z, h)
        t_prev = float(t)
        yield z


def ratio_test(sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(converged, largest consecutive ratio) per case of term sizes (K, n_terms): the guard's
    test, every term no larger than the one before it, and every size finite."""
    finite = np.all(np.isfinite(sizes), axis=1)
    ok = np.all(sizes[:, 1:] <= sizes[:, :-1], axis=1) & finite
    with np.errstate(divide="ignore", invalid="ignore"):
        steps = sizes[:, 1:] / sizes[:, :-1]
    worst = np.max(steps, axis=1) if steps.shape[1] else np.zeros(sizes.shape[0])
    return ok, np.where(finite, worst, np.inf)


def certify(plant: Plant, table: GainTable, settings: ThetaDSettings, envelope: Envelope,
            progress: Callable[[int, int], None] | None = None) -> Certificate:
    """Apply the guard's ratio test at every gain row and every grid state (module docstring).

    Raises
    ------
    ConfigError
        For a discrete-form table (not supported), or a state count that does not match.
    """
    from fsw.laws.thetad_batch import BatchedThetaD

    if table.form != "continuous":
        raise ConfigError("certify: the convergence certificate is for continuous-form gain "
                          "tables (this one is discrete: set discrete = false)")
    if len(envelope.names) != plant.n:
        raise ConfigError(f"certify: the envelope has {len(envelope.names)} axes, the plant "
                          f"{plant.n} states")
    law = BatchedThetaD(plant, table, ThetaDSettings(
        n_terms=settings.n_terms, theta=settings.theta, guard="truncate",
        guard_measure=settings.guard_measure, kernel="numpy"))
    if envelope.size * table.cycles > MAX_PAIRS:
        raise ConfigError(f"certify: {envelope.size} grid points × {table.cycles} rows = "
                          f"{envelope.size * table.cycles:.3g} pairs, more than {MAX_PAIRS:.0e} "
                          f"(lower --points)")
    xs = envelope.grid()
    n_points, rows = xs.shape[0], table.cycles
    converged = np.zeros((rows, n_points), dtype=bool)
    ratio = np.zeros((rows, n_points), dtype=np.float32)
    t_rows = table.arrays["t_ns"][:rows] * 1e-9
    usable = np.asarray(table.arrays["usable"], dtype=bool)
    fixed = reference_context_of(plant) is None     # A(x), B(x) the same at every row
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        a_x, b_x = (A_batch(plant, xs), B_batch(plant, xs)) if fixed else (None, None)
    for k, z in enumerate(predicted_contexts(plant, t_rows)):
        # a state where the model is singular (r = 0 of a two-body plant) gives non-finite
        # terms: not converged, and counted (``nonfinite_pairs``), not warned about per row
        with held_context_of(plant, float(t_rows[k]), z), np.errstate(all="ignore"), \
                warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            _, _, sizes = law.evaluate(k, xs, a_x, b_x)
        ok, worst = ratio_test(sizes)
        # an unusable row runs T0 alone: no series, so no guard trip to certify against
        converged[k], ratio[k] = (ok, worst) if usable[k] else (True, np.nan)
        if progress is not None:
            progress(k + 1, rows)
    meta = {"n_terms": settings.n_terms, "theta": float(settings.theta),
            "guard_measure": settings.guard_measure, "plant": plant.name,
            "state_units": list(plant.state_units),
            "schedule": {"variable": plant.schedule[0], "unit": plant.schedule[1]},
            "grid": {"dt_ns": table.dt_ns, "tf_ns": table.tf_ns}}
    return Certificate(envelope, converged, ratio, table.content_hash, meta)
