"""The ``thetad`` command line.

``thetad run SCENARIO [--controller thetad|fsdre] [--set KEY=VALUE ...] [--json]``
``thetad design SCENARIO --out gains.npz [--set ...]``
``thetad sweep SCENARIO --vary NAME=start:stop:count [...] [--out DIR] [--json]``
``thetad scenarios``

Exit codes: 0 success, 2 bad input (configuration, plant file, gain table), 3 run aborted by a
fault (a lockstep peer that stopped answering), 4 verify found a differing command, 5 inspect
read a damaged or truncated log (what was complete is reported), 1 anything else.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from fsw.blas import pin_single_thread
from fsw.errors import ConfigError, GainTableError
from replay.log_reader import LogError
from sim.engine.links import LockstepTimeout
from telemetry.mcap_sink import LogWriteError

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_RUN_ABORTED = 3
EXIT_VERIFY_MISMATCH = 4
EXIT_LOG_DAMAGED = 5


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="thetad", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario: flight software against the truth")
    run.add_argument("scenario", help="built-in name (see 'thetad scenarios'), a .toml or a plant .py")
    run.add_argument("--controller", choices=("thetad", "fsdre"), help="control law (default: scenario's)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario key; VALUE is TOML (repeatable)")
    run.add_argument("--json", action="store_true", help="print one JSON summary object on stdout")
    run.add_argument("--rate", type=float, metavar="HZ",
                     help="flight cycle rate (for time-scheduled plants it also sets dt = 1/HZ)")
    run.add_argument("--budget-us", type=float, metavar="N",
                     help="control-step budget per cycle, µs (default: the cycle period)")
    run.add_argument("--pacing", choices=("fast", "realtime", "lockstep"),
                     help="fast (default, deterministic), realtime (wall clock), lockstep")
    run.add_argument("--accel", type=float, metavar="X",
                     help="realtime acceleration: simulated seconds per wall second")
    run.add_argument("--gains", type=Path, help="boot from this gain table instead of designing one")
    run.add_argument("--out-dir", type=Path, default=None,
                     help="where run products go (default: runs/<scenario>-<controller>)")
    run.add_argument("--out", type=Path, default=None, metavar="RUN.mcap",
                     help="MCAP log of every cycle (default: <out-dir>/run.mcap)")
    run.add_argument("--no-log", action="store_true", help="do not write the MCAP log")
    run.add_argument("--rrd", type=Path, metavar="RUN.rrd",
                     help="save a Rerun recording of the run with a default blueprint")
    run.add_argument("--rerun-connect", metavar="URL",
                     help="stream live to a running Rerun viewer, e.g. "
                          "rerun+http://127.0.0.1:9876/proxy (never stalls the loop: drops counted)")
    run.add_argument("--rerun-every", type=int, default=1, metavar="N",
                     help="decimation: stream every N-th cycle (default 1)")
    run.add_argument("--mavlink", metavar="tlog:PATH|udp:HOST:PORT",
                     help="frame every command as MAVLink 2 HIL_ACTUATOR_CONTROLS into a .tlog "
                          "or to a UDP peer (non-blocking, drops counted)")
    run.add_argument("--flush-every", type=int, default=100, metavar="N",
                     help="close an MCAP chunk every N cycles (a crash loses at most N)")

    design = sub.add_parser("design", help="design a gain table offline and write it")
    design.add_argument("scenario")
    design.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    design.add_argument("--out", type=Path, required=True, help="gain table file (.npz)")

    sweep = sub.add_parser("sweep", help="run a scenario over a grid of initial conditions")
    sweep.add_argument("scenario")
    sweep.add_argument("--vary", action="append", required=True, metavar="NAME=start:stop:count",
                       help="a swept quantity (repeatable: the full grid is run)")
    sweep.add_argument("--controller", choices=("thetad", "fsdre"))
    sweep.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    sweep.add_argument("--out", type=Path, default=None,
                       help="output directory (default: runs/sweep-<scenario>)")
    sweep.add_argument("--json", action="store_true", help="print the table as one JSON object")

    insp = sub.add_parser("inspect", help="what a run log holds (channels, timing, outcomes)")
    insp.add_argument("log", type=Path)
    insp.add_argument("--json", action="store_true")

    ver = sub.add_parser("verify", help="re-execute a run from its log and compare every command")
    ver.add_argument("log", type=Path)
    ver.add_argument("--json", action="store_true")

    rep = sub.add_parser("replay", help="re-stream a log into Rerun (file or live viewer)")
    rep.add_argument("log", type=Path)
    rep.add_argument("--rrd", type=Path, metavar="OUT.rrd", help="write a Rerun recording")
    rep.add_argument("--rerun-connect", metavar="URL",
                     help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    rep.add_argument("--speed", type=float, default=1.0, metavar="X",
                     help="live replay at X times simulated time (0: as fast as possible)")
    rep.add_argument("--rerun-every", type=int, default=1, metavar="N",
                     help="live replay: every N-th cycle")
    rep.add_argument("--json", action="store_true")

    plot = sub.add_parser("plot", help="PNG figures of one or more logs (and their differences)")
    plot.add_argument("logs", type=Path, nargs="+")
    plot.add_argument("--out", type=Path, required=True, help="output directory")

    cmp_ = sub.add_parser("compare", help="side-by-side table of two logs")
    cmp_.add_argument("log_a", type=Path)
    cmp_.add_argument("log_b", type=Path)
    cmp_.add_argument("--plot", type=Path, metavar="DIR", help="also plot the differences into DIR")
    cmp_.add_argument("--json", action="store_true")

    exp = sub.add_parser("export", help="one table per channel of a log (CSV or Parquet)")
    exp.add_argument("log", type=Path)
    exp.add_argument("--format", choices=("csv", "parquet"), default="csv")
    exp.add_argument("--out", type=Path, required=True, help="output directory")

    hil_fsw = sub.add_parser("hil-fsw", help="HIL flight process: answer MAVLink frames over UDP")
    hil_fsw.add_argument("scenario")
    hil_fsw.add_argument("--gains", type=Path, required=True, help="gain table to boot from")
    hil_fsw.add_argument("--listen", default="127.0.0.1:14560", metavar="HOST:PORT",
                         help="UDP address to bind (port 0: a free one, printed on stdout)")
    hil_fsw.add_argument("--idle-timeout", type=float, default=10.0, metavar="S",
                         help="abort when no frame arrives for S seconds")
    hil_fsw.add_argument("--out", type=Path, default=None, metavar="FLIGHT.mcap",
                         help="the flight process's own MCAP log (what it saw and did)")
    hil_sim = sub.add_parser("hil-sim", help="HIL truth process: drive a hil-fsw over UDP in lockstep")
    hil_sim.add_argument("scenario")
    hil_sim.add_argument("--connect", default="127.0.0.1:14560", metavar="HOST:PORT",
                         help="the hil-fsw's UDP address")
    hil_demo = sub.add_parser("hil", help="demo: start hil-fsw and hil-sim on loopback, one command")
    hil_demo.add_argument("scenario")
    hil_demo.add_argument("--out-dir", type=Path, default=None,
                          help="where the gain table goes (default: runs/<scenario>-<controller>-hil)")
    hil_demo.add_argument("--compare", action="store_true",
                          help="also run in-process and report the differences")
    hil_demo.add_argument("--no-log", action="store_true",
                          help="do not write the flight process's log (<out-dir>/flight.mcap)")
    for p in (hil_fsw, hil_sim, hil_demo):
        p.add_argument("--controller", choices=("thetad", "fsdre"))
        p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
        p.add_argument("--json", action="store_true", help="print one JSON summary object")
    for p in (hil_sim, hil_demo):
        p.add_argument("--timeout", type=float, default=1.0, metavar="S",
                       help="lockstep: wait S seconds for each command before re-sending")
        p.add_argument("--retries", type=int, default=3, metavar="N",
                       help="re-send a frame N times before aborting the run")

    mc = sub.add_parser("campaign", help="Monte Carlo dispersion campaign: one table of N cases")
    mc.add_argument("scenario")
    mc.add_argument("--samples", type=int, required=True, metavar="N")
    mc.add_argument("--seed", type=int, default=0, metavar="S", help="campaign seed (default 0)")
    mc.add_argument("--disperse", action="append", default=[], metavar="KEY=DIST",
                    help="uniform(lo,hi), normal(mean,std) or normal(mean,std,lo,hi) (repeatable)")
    mc.add_argument("--workers", type=int, default=0, metavar="K",
                    help="run on a local Dask cluster of K worker processes (0: in this process)")
    mc.add_argument("--scheduler", metavar="ADDRESS",
                    help="run on an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")
    mc.add_argument("--batch", type=int, default=1, metavar="K",
                    help="run K cases at once on the batched fast path (time-scheduled plants "
                         "with their own truth, no sensor/actuator models or faults)")
    mc.add_argument("--design-per-case", action="store_true",
                    help="design each case's own gain table (default: one nominal table)")
    mc.add_argument("--controller", choices=("thetad", "fsdre"))
    mc.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    mc.add_argument("--out", type=Path, default=None, help="output directory "
                                                           "(default: runs/campaign-<scenario>)")
    mc.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    mcc = sub.add_parser("campaign-case", help="re-run one campaign case with full logging")
    mcc.add_argument("campaign_dir", type=Path)
    mcc.add_argument("case", type=int)
    mcc.add_argument("--out", type=Path, default=None, metavar="CASE.mcap",
                     help="MCAP log (default: <campaign_dir>/case-<N>.mcap)")
    mcc.add_argument("--json", action="store_true")

    camp = sub.add_parser("fault-campaign", help="a handful of faults x the scenarios: outcome table")
    camp.add_argument("--scenarios", default="benchmark2d,rlv,j2formation,consensus")
    camp.add_argument("--faults", default=None,
                      help="comma-separated (default: all of none, sensor_dropout, sensor_nan, "
                           "sensor_stale, sensor_bias, actuator_stuck, actuator_lost, cpu_overload)")
    camp.add_argument("--json", action="store_true")

    sub.add_parser("scenarios", help="list the built-in scenarios")
    return parser


def _overrides(items: Sequence[str], controller: str | None = None, rate_hz: float | None = None,
               budget_us: float | None = None, pacing: str | None = None,
               accel: float | None = None) -> dict[str, Any]:
    from config.scenario import parse_override

    out = dict(parse_override(item) for item in items)
    if controller is not None:
        out["controller"] = controller
    if rate_hz is not None:
        if not rate_hz > 0:
            raise ConfigError(f"--rate {rate_hz:g}: expected a positive rate in Hz")
        period_ns = 1e9 / rate_hz
        if abs(period_ns - round(period_ns)) > 1e-6:
            raise ConfigError(f"--rate {rate_hz:g}: period {period_ns} ns is not a whole number "
                              f"of nanoseconds")
        out["rate"] = rate_hz
    if budget_us is not None:
        if not budget_us > 0:
            raise ConfigError(f"--budget-us {budget_us:g}: expected a positive number of µs")
        out["budget_us"] = budget_us
    if pacing is not None:
        out["pacing"] = pacing
    if accel is not None:
        if not accel > 0:
            raise ConfigError(f"--accel {accel:g}: expected a positive factor")
        out["accel"] = accel
    return out


def _cmd_run(args: argparse.Namespace) -> int:
    from sim.app.progress import LazyProgress
    from config.scenario import load_scenario
    from sim.engine.kinds import format_summary, run_and_summarize
    from sim.engine.run import outputs_of
    from telemetry.jsonsafe import dumps

    scenario = load_scenario(args.scenario, _overrides(args.overrides, args.controller, args.rate,
                                                       args.budget_us, args.pacing, args.accel))
    out_dir = args.out_dir or Path("runs") / f"{scenario['scenario']}-{scenario['controller']}"
    log_path = None if args.no_log else (args.out or out_dir / "run.mcap")
    if log_path is not None:
        _check_writable(log_path)
    if args.flush_every < 1:
        raise ConfigError(f"--flush-every {args.flush_every}: expected an integer >= 1")
    if args.rrd is not None:
        _check_writable(args.rrd)
    mavlink = args.mavlink
    if mavlink is not None:
        from telemetry.mavlink_commands import parse_output

        try:
            kind, target = parse_output(mavlink)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if kind == "tlog":
            _check_writable(Path(target))
    outputs = outputs_of(log_path, args.flush_every, mavlink, args.rerun_connect,
                         args.rerun_every, args.rrd)
    gains = args.gains or out_dir / "gains.npz"
    progress = None if args.json else LazyProgress(f"{scenario['scenario']}")
    try:
        summary = run_and_summarize(scenario, gains, design=args.gains is None,
                                    progress=progress, outputs=outputs)
    finally:
        if progress is not None:
            progress.close()
    if args.rrd is not None:
        summary["rrd"] = {"path": str(args.rrd), "bytes": args.rrd.stat().st_size}
    print(dumps(summary) if args.json else format_summary(scenario, summary))
    return EXIT_OK


def _check_writable(path: Path) -> None:
    """Refuse an output path that cannot be written, before the run starts."""
    import os

    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {path}: cannot create the folder '{parent}': {exc.strerror}") from exc
    if path.is_dir() or not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ConfigError(f"--out {path}: not a writable file path")


def _host_port(flag: str, value: str) -> tuple[str, int]:
    host, _, port = value.rpartition(":")
    if not host or not port.isdigit() or int(port) > 65535:
        raise ConfigError(f"{flag} {value!r}: expected HOST:PORT (port 0-65535)")
    return host, int(port)


def _check_link_times(args: argparse.Namespace) -> None:
    if not args.timeout > 0:
        raise ConfigError(f"--timeout {args.timeout:g}: expected a positive number of seconds")
    if args.retries < 0:
        raise ConfigError(f"--retries {args.retries}: expected an integer >= 0")


def _hil_output(args: argparse.Namespace, summary: dict) -> int:
    from telemetry.jsonsafe import dumps

    if args.json:
        print(dumps(summary))
    else:
        h = summary["hil"]
        print(f"hil {summary['scenario']} / {summary['controller']}: {h['cycles']} cycles, "
              f"J = {summary['cost']:.6g}, {h['cycles_per_s']:.0f} cycles/s, round trip median "
              f"{h['rtt_median_us']:.0f} us (p99 {h['rtt_p99_us']:.0f}, max {h['rtt_max_us']:.0f}), "
              f"{h['retransmits']} re-sends")
        for key in ("touchdown", "tracking"):
            if key in summary:
                print(f"  {key}: {summary[key]}")
        if "vs_in_process" in summary:
            print(f"  vs in-process: {summary['vs_in_process']}")
    return EXIT_OK


def _cmd_hil_fsw(args: argparse.Namespace) -> int:
    from sim.engine.hil import serve_flight
    from config.scenario import load_scenario
    from telemetry.jsonsafe import dumps

    host, port = _host_port("--listen", args.listen)
    if not args.idle_timeout > 0:
        raise ConfigError(f"--idle-timeout {args.idle_timeout:g}: expected a positive number of s")
    scenario = load_scenario(args.scenario, _overrides(args.overrides, args.controller))
    if args.out is not None:
        _check_writable(args.out)
    stats = serve_flight(scenario, args.gains, host, port, args.idle_timeout,
                         ready=lambda p: print(f"listening on {host}:{p}", flush=True),
                         log_path=args.out)
    print(dumps(stats) if args.json else f"hil-fsw: {stats}", flush=True)
    return EXIT_OK


def _cmd_hil_sim(args: argparse.Namespace) -> int:
    from sim.engine.hil import UdpLink, run_truth, summarize_hil
    from config.scenario import load_scenario

    host, port = _host_port("--connect", args.connect)
    _check_link_times(args)
    scenario = load_scenario(args.scenario, _overrides(args.overrides, args.controller))
    link = UdpLink(host, port)
    try:
        run = run_truth(scenario, link, args.timeout, args.retries)
    finally:
        link.close()
    return _hil_output(args, summarize_hil(scenario, run))


def _cmd_hil(args: argparse.Namespace) -> int:
    from sim.engine.run import design_for, run_scenario
    from sim.engine.hil import check_hil_scenario, compare_in_process, run_two_process, summarize_hil
    from config.scenario import load_scenario
    from fsw.gains.table import save

    _check_link_times(args)
    scenario = load_scenario(args.scenario, _overrides(args.overrides, args.controller))
    check_hil_scenario(scenario)
    out_dir = args.out_dir or Path("runs") / f"{scenario['scenario']}-{scenario['controller']}-hil"
    gains = out_dir / "gains.npz"
    _check_writable(gains)
    save(design_for(scenario), gains)
    overrides = list(args.overrides) + ([f'controller="{args.controller}"'] if args.controller else [])
    flight_log = None if args.no_log else out_dir / "flight.mcap"
    run = run_two_process(scenario, args.scenario, gains, overrides, args.timeout, args.retries,
                          flight_log=flight_log)
    summary = summarize_hil(scenario, run)
    if args.compare:
        summary["vs_in_process"] = compare_in_process(run, run_scenario(scenario, gains, design=False))
    return _hil_output(args, summary)


def _cmd_campaign(args: argparse.Namespace) -> int:
    from sim.studies.campaign import CampaignSpec, run_campaign, save_spec, summarize_campaign, write_products
    from sim.app.progress import LazyProgress
    from telemetry.jsonsafe import dumps

    if args.workers < 0:
        raise ConfigError(f"--workers {args.workers}: expected an integer >= 0")
    if args.samples < 1:
        raise ConfigError(f"--samples {args.samples}: expected an integer >= 1")
    overrides = _overrides(args.overrides, args.controller)
    spec = CampaignSpec(args.scenario, args.samples, args.seed, list(args.disperse), overrides,
                        args.design_per_case)
    out_dir = args.out or Path("runs") / f"campaign-{Path(args.scenario).stem}"
    _check_writable(out_dir / "summary.json")
    progress = None if args.json else LazyProgress(f"campaign {args.scenario}")
    try:
        rows = run_campaign(spec, args.workers, args.scheduler, progress, args.batch)
    finally:
        if progress is not None:
            progress.close()
    summary = summarize_campaign(spec, rows)
    save_spec(out_dir, spec)
    summary["products"] = [str(p) for p in write_products(out_dir, spec, rows, summary)]
    if args.json:
        print(dumps(summary))
    else:
        print(f"{summary['scenario']}: {summary['samples']} cases, {summary['accepted']} accepted "
              f"({summary['success_rate']:.1%}), {summary['errors']} errors; failed cases: "
              f"{summary['failed_cases'][:20]}{' ...' if len(summary['failed_cases']) > 20 else ''}")
        for key, p in summary["percentiles"].items():
            print(f"  {key:<12} " + "  ".join(f"{k} {v:.4g}" for k, v in p.items()))
        print(f"  products in {out_dir}/")
    return EXIT_OK


def _cmd_campaign_case(args: argparse.Namespace) -> int:
    from sim.studies.campaign import rerun_case
    from telemetry.jsonsafe import dumps

    log = args.out or args.campaign_dir / f"case-{args.case}.mcap"
    _check_writable(log)
    row = rerun_case(args.campaign_dir, args.case, log)
    row["log"] = str(log)
    print(dumps(row) if args.json else "\n".join(f"{k}: {v}" for k, v in row.items()))
    return EXIT_OK


def _cmd_fault_campaign(args: argparse.Namespace) -> int:
    from sim.studies.fault_campaign import CAMPAIGN_FAULTS, run_campaign
    from config.scenario import builtin_names
    from telemetry.jsonsafe import dumps

    scenarios = [s for s in args.scenarios.split(",") if s]
    faults = list(CAMPAIGN_FAULTS) if args.faults is None else [f for f in args.faults.split(",") if f]
    for s in scenarios:
        if s not in ("benchmark2d", "rlv", "j2formation", "consensus"):
            raise ConfigError(f"--scenarios: {s!r}, expected some of benchmark2d, rlv, "
                              f"j2formation, consensus")
    for f in faults:
        if f not in CAMPAIGN_FAULTS:
            raise ConfigError(f"--faults: {f!r}, expected some of {list(CAMPAIGN_FAULTS)}")
    progress = None if args.json else (lambda s, f: print(f"  running {s} / {f}", file=sys.stderr))
    rows = run_campaign(scenarios, faults, progress)
    if args.json:
        print(dumps({"rows": rows}))
        return EXIT_OK
    print("| scenario | fault | window s | accepted | outcome | degradation (cycles) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        window = "-" if not r["window_s"] else f"{r['window_s'][0]:g}–{r['window_s'][1]:g}"
        print(f"| {r['scenario']} | {r['fault']} | {window} | {'yes' if r['accepted'] else 'NO'} "
              f"| {r['outcome']} | {r['degradation']} |")
    return EXIT_OK


def _cmd_design(args: argparse.Namespace) -> int:
    from fsw.gains.table import save
    from sim.engine.run import design_for
    from config.scenario import load_scenario

    scenario = load_scenario(args.scenario, _overrides(args.overrides))
    table = design_for(scenario)
    save(table, args.out)
    print(f"{args.out}: {table.cycles} cycles, {table.meta['unusable_cycles']} unusable, "
          f"hash {table.content_hash}")
    return EXIT_OK


def _cmd_sweep(args: argparse.Namespace) -> int:
    import json as _json

    from rich.console import Console
    from rich.table import Table

    from sim.app.progress import LazyProgress
    from config.scenario import load_scenario
    from sim.studies.sweep import outcome_columns, parse_vary, plot_sweep, run_sweep
    from telemetry.jsonsafe import dumps, to_jsonable

    overrides = _overrides(args.overrides, args.controller)
    base = load_scenario(args.scenario, overrides)
    axes = [parse_vary(text, base["sweep_aliases"]) for text in args.vary]
    out_dir = args.out or Path("runs") / f"sweep-{base['scenario']}"
    out_dir.mkdir(parents=True, exist_ok=True)
    progress = None if args.json else LazyProgress(f"sweep {base['scenario']}", after_s=0.0)
    try:
        cases = run_sweep(args.scenario, axes, overrides, out_dir, progress)
    finally:
        if progress is not None:
            progress.close()
    rows = [{**case.inputs, **outcome_columns(case.summary)} for case in cases]
    plot_cfg = base["sweep_plot"]
    figure = None
    if plot_cfg:
        figure = plot_sweep(cases, out_dir / "sweep.png", plot_cfg.get("x", "t"),
                            list(plot_cfg.get("y", [])),
                            f"{base['scenario']} / {base['controller']}: " +
                            ", ".join(f"{a.name} swept" for a in axes))
    report = {"scenario": base["scenario"], "controller": base["controller"],
              "axes": [{"name": a.name, "key": a.key, "index": a.index, "unit": a.unit,
                        "values": list(a.values)} for a in axes],
              "cases": rows, "figure": str(figure) if figure else None,
              "success_rate": (sum(bool(r.get("ok")) for r in rows) / len(rows)
                               if rows and "ok" in rows[0] else None)}
    (out_dir / "sweep.json").write_text(_json.dumps(to_jsonable(report), indent=1))
    if args.json:
        print(dumps(report))
        return EXIT_OK
    table = Table(title=f"sweep {base['scenario']} / {base['controller']} ({len(rows)} cases)")
    for col in rows[0]:
        table.add_column(col, justify="right")
    for row in rows:
        table.add_row(*(f"{v:.6g}" if isinstance(v, float) else str(v) for v in row.values()))
    Console(highlight=False).print(table)
    print(f"written: {out_dir / 'sweep.json'}" + (f", {figure}" if figure else ""))
    return EXIT_OK


def _cmd_inspect(args: argparse.Namespace) -> int:
    from replay.inspect_log import format_inspect, inspect_log
    from replay.log_reader import read_log
    from telemetry.jsonsafe import dumps

    log = read_log(args.log)
    summary = inspect_log(log)
    print(dumps(summary) if args.json else format_inspect(summary))
    return EXIT_OK if log.complete else EXIT_LOG_DAMAGED


def _cmd_verify(args: argparse.Namespace) -> int:
    from replay.log_reader import read_log
    from replay.verify import verify_log
    from telemetry.jsonsafe import dumps

    t0 = __import__("time").perf_counter()
    compared, mismatch, details = verify_log(read_log(args.log))
    seconds = __import__("time").perf_counter() - t0
    report = {"log": str(args.log), "cycles_compared": compared, "ok": mismatch is None,
              "commands_compared": details.get("commands_compared", compared),
              "cycles_per_second": compared / seconds if seconds > 0 else None,
              "first_mismatch": None if mismatch is None else {
                  "cycle": mismatch.cycle, "field": mismatch.field, "logged": mismatch.logged,
                  "replayed": mismatch.replayed}}
    if args.json:
        print(dumps(report))
    elif mismatch is None:
        print(f"verified: {report['commands_compared']} commands of {compared} cycles identical, "
              f"bit for bit "
              f"({report['cycles_per_second']:.0f} cycles/s)")
    else:
        print(f"MISMATCH at cycle {mismatch.cycle}, {mismatch.field}: logged {mismatch.logged!r}, "
              f"replayed {mismatch.replayed!r}")
    return EXIT_OK if mismatch is None else EXIT_VERIFY_MISMATCH


def _cmd_replay(args: argparse.Namespace) -> int:
    from replay.log_reader import read_log
    from replay.rerun_replay import replay_live, replay_to_rrd
    from telemetry.jsonsafe import dumps

    if args.rrd is None and args.rerun_connect is None:
        raise ConfigError("replay: give --rrd OUT.rrd or --rerun-connect URL (or both)")
    if args.rerun_every < 1:
        raise ConfigError(f"--rerun-every {args.rerun_every}: expected an integer >= 1")
    if not (args.speed >= 0):
        raise ConfigError(f"--speed {args.speed:g}: expected a number >= 0 (0: as fast as possible)")
    if args.rrd is not None:
        _check_writable(args.rrd)
    log = read_log(args.log)
    report: dict[str, Any] = {"log": str(args.log), "complete": log.complete}
    if args.rrd is not None:
        t0 = __import__("time").perf_counter()
        cycles = replay_to_rrd(log, args.rrd)
        seconds = __import__("time").perf_counter() - t0
        report["rrd"] = {"path": str(args.rrd), "cycles": cycles, "bytes": args.rrd.stat().st_size,
                         "cycles_per_second": cycles / seconds if seconds > 0 else None}
    if args.rerun_connect is not None:
        report["live"] = replay_live(log, args.rerun_connect, args.speed, args.rerun_every)
    if args.json:
        print(dumps(report))
    else:
        if "rrd" in report:
            r = report["rrd"]
            print(f"{r['path']}: {r['cycles']} cycles, {r['bytes']} bytes "
                  f"({r['cycles_per_second']:.0f} cycles/s)")
        if "live" in report:
            live = report["live"]
            print(f"streamed to {live['url']}: {live['sent']} rows sent, {live['dropped']} dropped, "
                  f"{live['decimated']} decimated in {live['wall_s']:.2f} s"
                  + (f" ({live['error']})" if live["error"] else ""))
    return EXIT_OK if log.complete else EXIT_LOG_DAMAGED


def _cmd_plot(args: argparse.Namespace) -> int:
    from replay.log_reader import read_log
    from replay.plots import plot_logs

    for path in plot_logs([read_log(p) for p in args.logs], args.out):
        print(path)
    return EXIT_OK


def _cmd_compare(args: argparse.Namespace) -> int:
    from replay.compare import compare_logs, format_compare
    from replay.log_reader import read_log
    from telemetry.jsonsafe import dumps

    a, b = read_log(args.log_a), read_log(args.log_b)
    rows = compare_logs(a, b)
    if args.json:
        print(dumps({"a": str(args.log_a), "b": str(args.log_b),
                     "rows": [{"quantity": k, "a": va, "b": vb} for k, va, vb in rows]}))
    else:
        print(format_compare(rows, (args.log_a.name, args.log_b.name)))
    if args.plot is not None:
        from replay.plots import plot_logs

        plot_logs([a, b], args.plot)
    return EXIT_OK


def _cmd_export(args: argparse.Namespace) -> int:
    from replay.export import export_log
    from replay.log_reader import read_log

    log = read_log(args.log)
    for path in export_log(log, args.out, args.format):
        print(path)
    return EXIT_OK if log.complete else EXIT_LOG_DAMAGED


def _cmd_scenarios(_args: argparse.Namespace) -> int:
    from config.scenario import builtin_names

    for name in builtin_names():
        print(name)
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``thetad`` console script; returns the exit code."""
    args = _parser().parse_args(argv)
    pin_single_thread()
    handlers = {"run": _cmd_run, "design": _cmd_design, "sweep": _cmd_sweep,
                "inspect": _cmd_inspect, "verify": _cmd_verify, "export": _cmd_export,
                "plot": _cmd_plot, "replay": _cmd_replay, "compare": _cmd_compare, "hil-fsw": _cmd_hil_fsw,
                "hil-sim": _cmd_hil_sim, "hil": _cmd_hil, "fault-campaign": _cmd_fault_campaign,
                "campaign": _cmd_campaign, "campaign-case": _cmd_campaign_case,
                "scenarios": _cmd_scenarios}
    try:
        return handlers[args.command](args)
    except (ConfigError, GainTableError, LogError) as exc:
        print(f"thetad: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (LockstepTimeout, LogWriteError) as exc:
        print(f"thetad: run aborted: {exc}", file=sys.stderr)
        return EXIT_RUN_ABORTED


if __name__ == "__main__":
    sys.exit(main())
