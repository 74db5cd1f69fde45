"""Monte Carlo dispersion campaigns: N dispersed cases of a scenario, one outcome table.

``thetad campaign rlv --samples 1000 --seed 7 --disperse h0=normal(10000,300)
--disperse gamma0=uniform(-32,-28) --workers 2 --out runs/campaign-rlv``

- Dispersions: ``KEY=uniform(lo,hi)``, ``KEY=normal(mean,std)`` or ``KEY=normal(mean,std,lo,hi)``
  (truncated to [lo, hi] by redrawing). KEY is a scenario key with a number value, ``x0[i]``,
  or one of the scenario's sweep aliases (RLV: ``v0``, ``gamma0`` in deg, ``h0``, ``X0``).
- One seed per case: ``numpy.random.SeedSequence([seed, case])``; it draws the case's dispersed
  values (in the order the ``--disperse`` options are given) and seeds its sensor noise. A case
  depends on (scenario, dispersions, seed, case index) only, never on which worker ran it or
  when, so the table is the same for any number of workers.
- The gain table is designed once, from the nominal scenario, and every case boots from it (a
  flight table is precomputed for the nominal trajectory; the dispersions are what the vehicle
  meets in flight). ``design_per_case`` designs each case's own table instead (the seed's
  Algorithm 1 from each case's initial state).
- Execution: sequential in this process, or on Dask distributed (a LocalCluster with
  ``workers`` single-threaded processes, or an existing scheduler at ``scheduler``).
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import os
import re
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from fsw.errors import ConfigError
from config.scenario import load_scenario
from sim.engine.loop import TruthDiverged
from sim.studies.interruptions import CampaignInterrupted
from sim.studies.sweep import Axis, apply_axis, parse_vary

_DIST = re.compile(r"^\s*(uniform|normal)\s*\(([^)]*)\)\s*$")


@dataclass(frozen=True)
class Dispersion:
    """One dispersed quantity: where it goes (an :class:`~sim.studies.sweep.Axis` without values) and
    its distribution."""

    axis: Axis
    kind: str                     # "uniform" or "normal"
    params: tuple[float, ...]     # (lo, hi) or (mean, std[, lo, hi])

    def centre(self) -> float:
        """The distribution's centre (uniform: the midpoint; normal: the mean, or the midpoint
        of its bounds when the mean lies outside them)."""
        if self.kind == "uniform":
            return 0.5 * (self.params[0] + self.params[1])
        mean = self.params[0]
        if len(self.params) == 4 and not self.params[2] <= mean <= self.params[3]:
            return 0.5 * (self.params[2] + self.params[3])
        return mean

    def draw(self, rng: np.random.Generator) -> float:
        if self.kind == "uniform":
            return float(rng.uniform(self.params[0], self.params[1]))
        mean, std = self.params[:2]
        lo, hi = self.params[2:] if len(self.params) == 4 else (-math.inf, math.inf)
        for _ in range(10_000):
            value = float(rng.normal(mean, std))
            if lo <= value <= hi:
                return value
        raise ConfigError(f"--disperse {self.axis.name}: no draw of normal({mean}, {std}) "
                          f"fell in [{lo}, {hi}] in 10000 tries")


def parse_dispersion(text: str, aliases: dict[str, Any]) -> Dispersion:
    """``KEY=uniform(lo,hi)`` | ``KEY=normal(mean,std)`` | ``KEY=normal(mean,std,lo,hi)``.

    Raises ConfigError naming the bad text and what is expected."""
    expected = ("expected KEY=uniform(lo,hi), KEY=normal(mean,std) or "
                "KEY=normal(mean,std,lo,hi)")
    name, eq, spec = text.partition("=")
    m = _DIST.match(spec) if eq else None
    if not m or not name.strip():
        raise ConfigError(f"--disperse {text!r}: {expected}")
    kind = m.group(1)
    try:
        params = tuple(float(p) for p in m.group(2).split(","))
    except ValueError:
        raise ConfigError(f"--disperse {text!r}: {expected}") from None
    if not all(math.isfinite(p) for p in params):
        raise ConfigError(f"--disperse {text!r}: parameters must be finite numbers")
    if kind == "uniform" and (len(params) != 2 or not params[0] < params[1]):
        raise ConfigError(f"--disperse {text!r}: uniform(lo,hi) needs lo < hi")
    if kind == "normal" and (len(params) not in (2, 4) or not params[1] > 0
                             or (len(params) == 4 and not params[2] < params[3])):
        raise ConfigError(f"--disperse {text!r}: normal(mean,std[,lo,hi]) needs std > 0 and "
                          f"lo < hi")
    axis = parse_vary(f"{name.strip()}=0", aliases)
    return Dispersion(axis, kind, params)


def case_seed(seed: int, case: int) -> np.random.SeedSequence:
    """The seed sequence of one case (independent of every other case)."""
    return np.random.SeedSequence([int(seed), int(case)])


def case_inputs(dispersions: Sequence[Dispersion], seed: int, case: int) -> dict[str, float]:
    """The dispersed values of one case, by name, in display units."""
    rng = np.random.default_rng(case_seed(seed, case))
    return {d.axis.name: d.draw(rng) for d in dispersions}


def case_overrides(scenario_name: str, base_overrides: dict[str, Any],
                   dispersions: Sequence[Dispersion], inputs: dict[str, float],
                   sensor_seed: int) -> dict[str, Any]:
    """The scenario overrides of one case (the dispersed values and the case's sensor seed)."""
    base = load_scenario(scenario_name, base_overrides)
    values = copy.deepcopy(base.overrides)
    for d in dispersions:
        head = d.axis.key.partition(".")[0]
        if head not in base.values:
            raise ConfigError(f"--disperse {d.axis.name}: unknown scenario key '{head}'")
        values.setdefault(head, copy.deepcopy(base.values[head]))
        apply_axis(values, d.axis, inputs[d.axis.name])
    # the case's sensor seed, over the sensor table as dispersed (a dispersed sensor.* key
    # is kept)
    values["sensor"] = {**values.get("sensor", base.values["sensor"]), "seed": sensor_seed}
    return values


@dataclass
class CampaignSpec:
    """What defines a campaign (and so every one of its cases)."""

    scenario: str
    samples: int
    seed: int
    dispersions: list[str]
    overrides: dict[str, Any]
    design_per_case: bool = False

    def parsed(self) -> list[Dispersion]:
        aliases = load_scenario(self.scenario, self.overrides)["sweep_aliases"]
        return [parse_dispersion(d, aliases) for d in self.dispersions]


def _case_row(spec: CampaignSpec, dispersions: Sequence[Dispersion],
              case: int) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The row of one case before its run (inputs, seed) and its overrides (None: refused)."""
    inputs = case_inputs(dispersions, spec.seed, case)
    sensor_seed = int(case_seed(spec.seed, case).generate_state(1)[0])
    row: dict[str, Any] = {"case": case, "sensor_seed": sensor_seed, **inputs}
    try:
        overrides = case_overrides(spec.scenario, spec.overrides, dispersions, inputs, sensor_seed)
    except ConfigError as exc:
        row.update(accepted=False, error=f"ConfigError: {exc}")
        return row, None
    row["overrides"] = json.dumps(overrides, sort_keys=True, default=str)
    return row, overrides


def _numbers(value: Any):
    """The numbers in a (nested) dict or list of them: a final state, by vehicle or not."""
    if isinstance(value, dict):
        for v in value.values():
            yield from _numbers(v)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _numbers(v)
    elif value is None or isinstance(value, (int, float)):
        yield value


def _finish(row: dict[str, Any], summary: dict[str, Any]) -> dict[str, Any]:
    from sim.studies.outcomes import accepted, key_outcomes

    row.update(key_outcomes(summary))
    finite = all(v is not None and math.isfinite(v) for v in _numbers(summary.get("final_state")))
    row["accepted"] = finite and accepted(summary)
    # the batched path's word for what the one-case engine raises as TruthDiverged
    row["error"] = "" if finite else "TruthDiverged: the truth's final state is not finite"
    return row


def run_case(spec: CampaignSpec, case: int, gains: bytes | None,
             log_path: str | None = None) -> dict[str, Any]:
    """Run case ``case`` of ``spec`` (booting from the nominal table ``gains`` unless the spec
    designs per case); returns its row: ``case``, ``sensor_seed``, inputs, outcomes,
    ``accepted``, ``error`` (a refused or failed case is a row too); flown on an estimator, also
    ``nees_per_cycle`` (the campaign's ``consistency``, :func:`summarize_campaign`)."""
    from fsw.runtime.blas import pin_single_thread
    from sim.studies.outcomes import run_summary

    pin_single_thread()
    row, overrides = _case_row(spec, spec.parsed(), case)
    if overrides is None:
        return row
    try:
        scenario = load_scenario(spec.scenario, overrides)
        if gains is not None:           # the case flies the nominal table, checked as that
            scenario = replace(scenario, nominal=nominal_scenario(spec))
        with tempfile.TemporaryDirectory() as tmp:
            table = Path(tmp) / "gains.npz"
            if gains is not None:
                table.write_bytes(gains)
            summary = run_summary(scenario, table, design=gains is None, log_path=log_path,
                                  keep_nees=True)
            if "nees_per_cycle" in summary:       # the case's part of the consistency test
                row["nees_per_cycle"] = summary.pop("nees_per_cycle")
            return _finish(row, summary)
    except (ConfigError, ValueError, ArithmeticError, TruthDiverged) as exc:
        row.update(accepted=False, error=f"{type(exc).__name__}: {exc}")
        return row


def run_batch_of_cases(spec: CampaignSpec, cases: Sequence[int], gains: bytes) -> list[dict[str, Any]]:
    """Run ``cases`` together on the batched fast path (:mod:`sim.studies.batch`)."""
    from fsw.runtime.blas import pin_single_thread
    from sim.studies.batch import run_batch

    pin_single_thread()
    dispersions = spec.parsed()
    prepared = [_case_row(spec, dispersions, c) for c in cases]
    nominal = nominal_scenario(spec)                         # the table's design basis
    runnable = [(row, replace(load_scenario(spec.scenario, o), nominal=nominal))
                for row, o in prepared if o is not None]
    with tempfile.TemporaryDirectory() as tmp:
        table = Path(tmp) / "gains.npz"
        table.write_bytes(gains)
        summaries = run_batch([sc for _, sc in runnable], table) if runnable else []
    for (row, _), summary in zip(runnable, summaries):
        _finish(row, summary)
    return [row for row, _ in prepared]


_nominal: dict[str, Any] = {}


def nominal_scenario(spec: CampaignSpec):
    """The campaign's scenario without dispersions (loaded once a process: a user plant file
    is not run again for every case)."""
    key = json.dumps([spec.scenario, spec.overrides], sort_keys=True, default=str)
    if key not in _nominal:
        _nominal.clear()
        _nominal[key] = load_scenario(spec.scenario, spec.overrides)
    return _nominal[key]


def nominal_table(spec: CampaignSpec) -> bytes:
    """The gain table every case boots from, designed from the nominal scenario."""
    from fsw.gains import table as gain_table
    from sim.engine.run import design_for

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "gains.npz"
        gain_table.save(design_for(load_scenario(spec.scenario, spec.overrides)), path)
        return path.read_bytes()


#: The journal of finished rows in a campaign directory: one JSON object a line, appended and
#: flushed as each case finishes (``--resume`` reads it). Its first line is its header: the
#: spec its rows were run with and that spec's fingerprint (:func:`spec_fingerprint`).
JOURNAL = "rows.jsonl"

#: The file a running campaign holds locked (an exclusive ``flock``), with its process id.
LOCK = "campaign.lock"


def spec_fingerprint(spec: CampaignSpec) -> str:
    """SHA-256 (hex) of everything that decides a case's row: the scenario, its overrides, the
    seed, the dispersions and whether each case designs its own table (not ``samples``: a case's
    row does not depend on how many there are)."""
    import hashlib
    from dataclasses import asdict

    identity = {k: v for k, v in asdict(spec).items() if k != "samples"}
    return hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()


def _first_spec_difference(ran: dict[str, Any], now: CampaignSpec) -> str:
    from dataclasses import asdict

    current = json.loads(json.dumps(asdict(now), default=str))
    for key in sorted(set(ran) | set(current)):
        if key != "samples" and ran.get(key) != current.get(key):
            return f"{key} {current.get(key)!r}, but its rows were run with {ran.get(key)!r}"
    return "a spec of another fingerprint"


_held_locks: dict[Path, list] = {}


class CampaignLock:
    """An exclusive lock on a campaign directory while a campaign runs in it, re-entrant in
    one process (the command holds it, and the run it starts takes it again).

    Raises
    ------
    ConfigError
        Another process holds it (two resumes of one campaign would run its cases twice).
    """

    def __init__(self, out_dir: Path) -> None:
        self.path = (Path(out_dir) / LOCK).resolve()

    def __enter__(self) -> "CampaignLock":
        import fcntl

        held = _held_locks.get(self.path)
        if held is not None:
            held[1] += 1
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.seek(0)
            pid = fh.read().strip() or "?"
            fh.close()
            raise ConfigError(f"campaign '{self.path.parent}': another process (pid {pid}) is "
                              f"running it; wait for it to end or stop it first") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        _held_locks[self.path] = [fh, 1]
        return self

    def __exit__(self, *exc) -> None:
        held = _held_locks[self.path]
        held[1] -= 1
        if held[1] == 0:
            del _held_locks[self.path]
            held[0].close()               # closing the file releases the lock


class RowJournal:
    """Finished rows, appended to ``out_dir/rows.jsonl`` as they come (None: kept in memory).

    With ``spec``, a journal begun for another spec (``campaign.json`` edited after the rows
    were run) is refused, naming the first difference; a new journal starts with the spec's
    header. Journals written before headers existed are read as they are.
    """

    def __init__(self, out_dir: Path | None, spec: CampaignSpec | None = None) -> None:
        self.path = None if out_dir is None else Path(out_dir) / JOURNAL
        self.rows: dict[int, dict[str, Any]] = {}
        header = None
        if self.path is not None and self.path.exists():
            for line in self.path.read_text().splitlines():
                if line.strip():
                    try:
                        row = json.loads(line)
                        case = int(row["case"]) if "journal" not in row else None
                    except (ValueError, TypeError, KeyError):   # a line cut by a crash: the
                        continue                                # case runs again
                    if case is None:
                        header = header or row
                    else:
                        self.rows[case] = row
        if spec is not None and header is not None and (
                header.get("fingerprint") != spec_fingerprint(spec)):
            raise ConfigError(f"campaign '{self.path.parent}': campaign.json says "
                              f"{_first_spec_difference(header.get('spec', {}), spec)} "
                              f"({JOURNAL}); it was edited after the campaign began: restore "
                              f"it, or start a new campaign in another folder")
        self._fh = None if self.path is None else open(self.path, "a")
        if self._fh is not None and self.path.stat().st_size:
            with open(self.path, "rb") as fh:            # a line cut by a crash: end it, so
                fh.seek(-1, os.SEEK_END)                 # the next line starts on its own
                if fh.read(1) != b"\n":
                    self._fh.write("\n")
        if self._fh is not None and spec is not None and header is None and not self.rows:
            from dataclasses import asdict
            from telemetry.jsonsafe import dumps

            self._fh.write(dumps({"journal": "thetad campaign rows", "spec": asdict(spec),
                                  "fingerprint": spec_fingerprint(spec)}) + "\n")
            self._fh.flush()

    def add(self, row: dict[str, Any]) -> None:
        self.rows[int(row["case"])] = row
        if self._fh is not None:
            from telemetry.jsonsafe import dumps

            self._fh.write(dumps(row) + "\n")
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()


def check_campaign(spec: CampaignSpec, batch: int = 1) -> None:
    """Refuse, as a ConfigError naming the bad value, a campaign :func:`run_campaign` cannot
    run (samples, batch size, dispersions, what the batched path does not take): the command
    calls it before it writes anything, so a refused campaign leaves an earlier one's
    directory as it was."""
    noise = spec.overrides.get("process_noise")
    if (isinstance(noise, dict) and "seed" in noise) or "process_noise.seed" in spec.overrides:
        raise ConfigError("key 'process_noise.seed': a campaign draws every case's process "
                          "noise from the case's own seed (its sensor seed's stream); an "
                          "explicit seed would give every case the same noise: drop it")
    if spec.samples < 1:
        raise ConfigError(f"--samples {spec.samples}: expected an integer >= 1")
    if batch < 1:
        raise ConfigError(f"--batch {batch}: expected an integer >= 1")
    dispersions = spec.parsed()                             # bad dispersions
    centre = {d.axis.name: d.centre() for d in dispersions}
    try:                    # every dispersed key exists and takes a value: before any case runs
        load_scenario(spec.scenario, case_overrides(spec.scenario, spec.overrides, dispersions,
                                                    centre, 0))
    except ConfigError as exc:
        raise ConfigError(f"{exc} (checked at each distribution's centre, before any case)"
                          if str(exc).startswith("--disperse") else
                          f"--disperse {', '.join(spec.dispersions)}: the scenario with the "
                          f"dispersed keys at their centres is refused: {exc}") from None
    if batch > 1:
        from sim.studies.batch import unsupported_reason

        if spec.design_per_case:
            raise ConfigError("--batch with --design-per-case: batched cases share one table")
        reason = unsupported_reason(load_scenario(spec.scenario, spec.overrides))
        if reason is not None:
            raise ConfigError(f"--batch {batch}: {reason}; run without --batch")


def run_campaign(spec: CampaignSpec, workers: int = 0, scheduler: str | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 batch: int = 1, out_dir: Path | None = None) -> list[dict[str, Any]]:
    """Every case's row, in case order. ``workers = 0`` and no scheduler: in this process.
    ``batch > 1``: groups of that many consecutive cases run together on the batched path.
    With ``out_dir``, every finished row is appended to its journal (``rows.jsonl``) as it
    comes, and the cases already there are not run again (``--resume``).

    Raises
    ------
    CampaignInterrupted
        The Dask cluster was lost (scheduler or every worker gone): the finished rows are in
        the journal.
    """
    with CampaignLock(out_dir) if out_dir is not None else contextlib.nullcontext():
        journal = RowJournal(out_dir, spec)        # an edited spec: refused before its checks
        try:
            check_campaign(spec, batch)
            missing = [c for c in range(spec.samples) if c not in journal.rows]
            chunks = [missing[i:i + batch] for i in range(0, len(missing), batch)]
            gains = None if spec.design_per_case or not chunks else nominal_table(spec)
            if chunks and workers == 0 and scheduler is None:
                for chunk in chunks:
                    for row in _run_chunk(spec, chunk, gains, batch > 1):
                        journal.add(row)
                    if progress is not None:
                        progress(len(journal.rows), spec.samples)
            elif chunks:
                _run_on_dask(spec, gains, chunks, batch > 1, workers, scheduler, progress,
                             journal)
            return [journal.rows[i] for i in range(spec.samples)]
        finally:
            journal.close()


def _run_chunk(spec: CampaignSpec, chunk: list[int], gains: bytes | None,
               batched: bool) -> list[dict[str, Any]]:
    if batched:
        return run_batch_of_cases(spec, chunk, gains)
    return [run_case(spec, c, gains) for c in chunk]


def _given(value):
    """The value itself (a task whose result the scheduler can recompute after a loss)."""
    return value


@contextlib.contextmanager
def _workers_ignore_sigint():
    """SIGINT ignored while the local cluster's processes start: they inherit it (an ignored
    signal stays ignored across exec), so a Ctrl-C reaches this process alone, which stops the
    campaign and closes the cluster, instead of every worker printing its own traceback."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


#: How often a chunk is re-run on another worker when its worker dies (Dask ``retries``).
DASK_RETRIES = 2


def _run_on_dask(spec: CampaignSpec, gains: bytes | None, chunks: list[list[int]], batched: bool,
                 workers: int, scheduler: str | None,
                 progress: Callable[[int, int], None] | None, journal: RowJournal) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler is None:
            with _workers_ignore_sigint():
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=40)
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="5s")
    except (OSError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        raise CampaignInterrupted(f"campaign: cannot reach the Dask scheduler "
                                  f"{scheduler or '(local)'}: {exc}") from None
    try:
        # the table as a task's result, not scattered data: if the worker holding it dies, the
        # scheduler recomputes it from the graph instead of forgetting what depends on it
        table = client.submit(_given, gains, pure=False) if gains is not None else None
        futures = [client.submit(_run_chunk, spec, chunk, table, batched, pure=False,
                                 retries=DASK_RETRIES) for chunk in chunks]
        # tracked on this client's own loop: without ``loop`` Dask takes the caller's current
        # client (a ``with Client(...)`` around the campaign), whose loop then waits on these
        # futures' events; a result lost with a worker and fetched again here fails with
        # "Event ... is bound to a different event loop"
        for future in as_completed(futures, loop=client.loop):
            for row in future.result():
                journal.add(row)
            if progress is not None:
                progress(len(journal.rows), spec.samples)
    except ConfigError:
        raise
    except Exception as exc:                 # the scheduler or the workers are gone
        raise CampaignInterrupted(
            f"campaign: the Dask cluster was lost after {len(journal.rows)} of {spec.samples} "
            f"cases ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); the "
            f"finished rows are kept" + (f" in {journal.path}" if journal.path else "")) from None
    finally:
        try:
            client.close()
        except Exception:
            pass
        if cluster is not None:
            try:
                cluster.close()
            except Exception:
                pass


# --- the campaign's products ------------------------------------------------------------------

#: Outcome columns summarized with percentiles, when present.
KEY_OUTCOMES = ("sink_ftps", "h_ft", "gamma_deg", "tracking_mm", "docking_max", "final_norm",
                "cost", "u_max")
PERCENTILES = (5, 50, 95, 99)


def summarize_campaign(spec: CampaignSpec, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rate against the scenario's acceptance and percentiles of the key outcomes."""
    ok = np.array([bool(r["accepted"]) for r in rows])
    out: dict[str, Any] = {
        "scenario": spec.scenario, "samples": len(rows), "seed": spec.seed,
        "dispersions": spec.dispersions, "accepted": int(ok.sum()),
        "success_rate": float(ok.mean()) if rows else 0.0,
        "failed_cases": [r["case"] for r in rows if not r["accepted"]],
        "errors": sum(1 for r in rows if r.get("error")),
        "percentiles": {},
    }
    for key in KEY_OUTCOMES:
        values = np.array([r[key] for r in rows if key in r and r[key] is not None], dtype=float)
        values = values[np.isfinite(values)]
        if values.size:
            out["percentiles"][key] = {f"p{p}": float(np.percentile(values, p))
                                       for p in PERCENTILES}
            out["percentiles"][key]["max"] = float(values.max())
    consistency = _consistency(rows)
    if consistency:
        out["consistency"] = consistency
    return out


def _nees_series(rows: list[dict[str, Any]]) -> tuple[list[list[float]], int]:
    """The cases' NEES series and the number of states they are over (the estimated states
    named by the rows' ``rms_err_*``); none when the cases flew on no estimator."""
    series = [r["nees_per_cycle"] for r in rows if r.get("nees_per_cycle")]
    states = max((sum(1 for k in r if k.startswith("rms_err_")) for r in rows), default=0)
    return series, states


def _consistency(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The Monte Carlo NEES test over the cases (:func:`sim.engine.estimation_error.
    ensemble_consistency`); empty when the cases flew on no estimator."""
    from sim.engine.estimation_error import ensemble_consistency

    series, states = _nees_series(rows)
    return ensemble_consistency(series, states) if series and states else {}


def write_products(out_dir: Path, spec: CampaignSpec, rows: list[dict[str, Any]],
                   summary: dict[str, Any]) -> list[Path]:
    """``cases.parquet`` (one row per case), ``summary.json``, and the figures."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out_dir.mkdir(parents=True, exist_ok=True)
    columns = list(dict.fromkeys(k for r in rows for k in r))
    table = pa.table({c: [r.get(c) for r in rows] for c in columns})
    pq.write_table(table, out_dir / "cases.parquet")
    from telemetry.jsonsafe import dumps

    (out_dir / "summary.json").write_text(dumps(summary, indent=1) + "\n")
    return [out_dir / "cases.parquet", out_dir / "summary.json",
            *plot_campaign(out_dir, spec, rows), *plot_consistency(out_dir, spec, rows)]


def plot_consistency(out_dir: Path, spec: CampaignSpec, rows: list[dict[str, Any]]) -> list[Path]:
    """``consistency.png``: the cases' mean NEES at each cycle against its 95 % χ² band (the
    Monte Carlo test of the estimator; nothing when the cases flew on no estimator)."""
    from sim.engine.estimation_error import ensemble_nees

    series, states = _nees_series(rows)
    if len(series) < 2 or not states:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cycles = ensemble_nees(series, states)
    summary = _consistency(rows)
    if not summary:                       # no cycle two cases reached with a finite NEES
        return []
    fig, ax = plt.subplots(figsize=(8.0, 3.6))
    ax.fill_between(cycles["cycle"], cycles["low"], cycles["high"], color="tab:green", alpha=0.25,
                    label=f"95 % band of χ²(N·{states})/N")
    ax.plot(cycles["cycle"], cycles["mean"], lw=0.8, color="tab:blue",
            label=f"mean NEES over the cases ({summary['runs']})")
    ax.axhline(states, color="k", lw=0.6, ls=":")
    ax.set_yscale("log")
    ax.set(xlabel="cycle", ylabel="NEES (states² / σ²)",
           title=f"{spec.scenario}: {summary['in_band']:.0%} of {summary['cycles']} cycles in "
                 f"the band (below {summary['below_band']:.0%}, above {summary['above_band']:.0%})")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    path = out_dir / "consistency.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return [path]


#: What each outcome column is, with its unit (the figures' axis labels).
OUTCOME_LABELS = {"sink_ftps": "sink rate at touchdown [ft/s]",
                  "h_ft": "altitude at X_f [ft]", "gamma_deg": "flight-path angle at X_f [deg]",
                  "tracking_mm": "tracking error at tf [mm]",
                  "docking_max": "largest docking error [R]", "final_norm": "|x(tf)|",
                  "cost": "cost J", "u_max": "peak |u| (control units)"}


def requirement_lines(spec: CampaignSpec) -> dict[str, list[float]]:
    """Each outcome's acceptance limits, as the values to draw (the scenario's own: the RLV's
    touchdown tolerances from its truth, the others' from :mod:`sim.truth.outcomes`)."""
    from sim.truth import outcomes

    lines = {"final_norm": [outcomes.FINAL_NORM_MAX],
             "tracking_mm": [outcomes.TRACKING_MAX_M * 1e3],
             "docking_max": [outcomes.DOCKING_MAX]}
    scenario = nominal_scenario(spec)
    if scenario.cfg.truth == "rlv":
        from config.plan import plan_of
        from sim.engine.vehicles import make_truth

        tol = make_truth(plan_of(scenario), substeps=1).tol
        lines.update(h_ft=[-tol["h_ft"], tol["h_ft"]],
                     gamma_deg=[-tol["gamma_deg"], tol["gamma_deg"]],
                     sink_ftps=[tol["sink_ftps"]])
    return lines


def plot_campaign(out_dir: Path, spec: CampaignSpec, rows: list[dict[str, Any]]) -> list[Path]:
    """Histograms of the key outcomes (labelled with their units, the acceptance limits drawn)
    and scatters of each outcome against each input (one dispersion: a grid of panels)."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    inputs = [d.axis for d in spec.parsed()]
    outcomes = [k for k in KEY_OUTCOMES if any(k in r for r in rows)]
    ok = np.array([bool(r["accepted"]) for r in rows])
    written = []
    if not outcomes or not rows:        # every case failed: nothing to draw (the table says why)
        return written
    limits = requirement_lines(spec)
    plant = nominal_scenario(spec).plant
    labels = dict(OUTCOME_LABELS)
    if plant.m == 1:
        labels["u_max"] = f"peak |{plant.control_names[0]}| [{plant.control_units[0]}]"

    def mark_limits(ax, key, values, vertical: bool) -> None:
        """The limits near the data drawn (dashed); one far off scale named instead (drawing
        it would squash the distribution into a line)."""
        finite = values[np.isfinite(values)]
        if not finite.size:
            return
        lo, hi = float(finite.min()), float(finite.max())
        span = max(hi - lo, 1e-12 * max(abs(lo), abs(hi), 1.0))
        far = []
        for value in limits.get(key, []):
            if lo - 3 * span <= value <= hi + 3 * span:
                (ax.axvline if vertical else ax.axhline)(value, color="tab:red", ls="--", lw=1)
            else:
                far.append(f"{value:g}")
        if far:
            ax.text(0.98, 0.95, "limit " + ", ".join(far) + " (off scale)", ha="right",
                    va="top", transform=ax.transAxes, fontsize=7, color="tab:red")

    cols = min(len(outcomes), 4)
    nrows = -(-len(outcomes) // cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.6 * cols, 3.0 * nrows), squeeze=False)
    for ax, key in zip(axes.flat, outcomes):
        values = np.array([r.get(key, np.nan) for r in rows], dtype=float)
        ax.hist(values[np.isfinite(values)], bins=30, color="tab:blue")
        mark_limits(ax, key, values, vertical=True)
        ax.set(xlabel=labels.get(key, key), ylabel="cases")
        ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))   # whole cases
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(outcomes):]:
        ax.set_visible(False)
    fig.suptitle(f"{spec.scenario}: {len(rows)} cases, {ok.mean():.1%} accepted "
                 f"(red: the acceptance limits)")
    fig.tight_layout()
    path = out_dir / "histograms.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    written.append(path)
    if inputs:
        pairs = [(key, axis) for key in outcomes for axis in inputs]
        cols = len(inputs) if len(inputs) > 1 else min(len(outcomes), 3)
        nrows = -(-len(pairs) // cols)
        fig, axes = plt.subplots(nrows, cols, figsize=(3.8 * cols, 3.0 * nrows), squeeze=False)
        for ax, (key, axis) in zip(axes.flat, pairs):
            y = np.array([r.get(key, np.nan) for r in rows], dtype=float)
            x = np.array([r[axis.name] for r in rows], dtype=float)
            ax.scatter(x[ok], y[ok], s=6, label="accepted")
            ax.scatter(x[~ok], y[~ok], s=10, color="tab:red", label="not accepted")
            mark_limits(ax, key, y, vertical=False)
            ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))
            ax.set(xlabel=f"{axis.name} [{axis.unit}]" if axis.unit else axis.name,
                   ylabel=labels.get(key, key))
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(pairs):]:
            ax.set_visible(False)
        axes[0, 0].legend(fontsize=7)
        fig.tight_layout()
        path = out_dir / "scatter.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def spec_of(out_dir: Path) -> CampaignSpec:
    """The spec a campaign directory was made with (``campaign.json``)."""
    path = out_dir / "campaign.json"
    if not path.is_file():
        raise ConfigError(f"'{out_dir}': no campaign.json (not a campaign output directory)")
    try:
        spec = CampaignSpec(**json.loads(path.read_text()))
    except (ValueError, TypeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"'{path}': not a campaign spec ({str(exc).splitlines()[0]})") from None
    checks = [("scenario", str), ("samples", int), ("seed", int), ("dispersions", list),
              ("overrides", dict), ("design_per_case", bool)]
    for key, kind in checks:
        value = getattr(spec, key)
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise ConfigError(f"'{path}': {key} is {value!r}, expected {kind.__name__}")
    return spec


def save_spec(out_dir: Path, spec: CampaignSpec) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    from dataclasses import asdict

    (out_dir / "campaign.json").write_text(json.dumps(asdict(spec), indent=1, default=str) + "\n")


def rerun_case(out_dir: Path, case: int, log_path: os.PathLike[str] | str) -> dict[str, Any]:
    """Re-run one case of a campaign with full logging (MCAP at ``log_path``)."""
    spec = spec_of(out_dir)
    if not 0 <= case < spec.samples:
        raise ConfigError(f"case {case}: the campaign has cases 0 to {spec.samples - 1}")
    gains = None if spec.design_per_case else nominal_table(spec)
    return run_case(spec, case, gains, log_path=str(log_path))
