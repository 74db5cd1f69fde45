"""Handlers of the log commands: ``thetad inspect``, ``verify``, ``replay``, ``plot``, ``compare``
and ``export``."""

from __future__ import annotations

import argparse
from typing import Any

from fsw.errors import ConfigError
from config.cli import (EXIT_LOG_DAMAGED, EXIT_OK, EXIT_VERIFY_MISMATCH, check_writable,
                             emit)


def cmd_inspect(args: argparse.Namespace) -> int:
    from replay.inspect_log import format_inspect, inspect_log
    from replay.log_reader import read_log
    from telemetry.jsonsafe import dumps

    log = read_log(args.log)
    summary = inspect_log(log)
    emit(dumps(summary) if args.json else format_inspect(summary))
    return EXIT_OK if log.complete else EXIT_LOG_DAMAGED


def cmd_verify(args: argparse.Namespace) -> int:
    from replay.log_reader import LogError, read_log
    from replay.verify import numerics_differences, verify_log
    from telemetry.jsonsafe import dumps

    if not (args.rtol >= 0.0) or args.rtol != args.rtol or args.rtol == float("inf"):
        raise ConfigError(f"--rtol {args.rtol:g}: expected a finite number >= 0")
    t0 = __import__("time").perf_counter()
    log = read_log(args.log)
    log.plant_file = args.plant
    try:
        compared, mismatch, details = verify_log(log, rtol=args.rtol)
    except LogError as exc:
        if log.complete:
            raise
        import sys

        print(f"thetad: error: {exc}", file=sys.stderr)   # a damaged log: its own exit code
        return EXIT_LOG_DAMAGED
    seconds = __import__("time").perf_counter() - t0
    numerics = numerics_differences(log) if mismatch is not None else {}
    report = {"log": str(args.log), "cycles_compared": compared, "ok": mismatch is None,
              "complete": log.complete,
              "commands_compared": details.get("commands_compared", compared),
              "estimates_compared": details.get("estimates_compared", 0),
              "cycles_per_second": compared / seconds if seconds > 0 else None,
              "first_mismatch": None if mismatch is None else {
                  "cycle": mismatch.cycle, "field": mismatch.field, "logged": mismatch.logged,
                  "replayed": mismatch.replayed},
              "rtol": args.rtol, "max_rel_diff": details.get("max_rel_diff"),
              "numerics_differ": numerics}
    if args.json:
        emit(dumps(report))
    elif mismatch is None:
        how = ("bit for bit" if args.rtol == 0 else
               f"to rtol {args.rtol:g} (largest relative difference "
               f"{report['max_rel_diff']:.3g})")
        estimates = (f" (and {report['estimates_compared']} estimates)"
                     if report["estimates_compared"] else "")
        print(f"verified: {report['commands_compared']} commands{estimates} of {compared} cycles "
              f"identical, {how} ({report['cycles_per_second']:.0f} cycles/s)")
        if not log.complete:
            print(f"INCOMPLETE log: only the {compared} cycles it still holds were verified "
                  f"({log.error})")
    else:
        print(f"MISMATCH at cycle {mismatch.cycle}, {mismatch.field}: logged {mismatch.logged!r}, "
              f"replayed {mismatch.replayed!r}")
        if numerics is None:
            print("  the log does not say which numeric kernels and library versions made it: if "
                  "it comes from another machine or version, compare with --rtol (e.g. 1e-12)")
        elif numerics:
            print("  the log was made with other numeric kernels or library versions than this "
                  "machine's (" + "; ".join(f"{k}: {a or '-'} there, {b or '-'} here"
                                            for k, (a, b) in numerics.items())
                  + "): compare with --rtol (e.g. 1e-12)")
    if mismatch is not None:
        return EXIT_VERIFY_MISMATCH
    return EXIT_OK if log.complete else EXIT_LOG_DAMAGED


def cmd_replay(args: argparse.Namespace) -> int:
    from replay.log_reader import read_log
    from replay.rerun_replay import recording_name, replay_live, replay_to_rrd
    from telemetry.jsonsafe import dumps

    if args.rrd is None and args.rerun_connect is None:
        raise ConfigError("replay: give --rrd OUT.rrd or --rerun-connect URL (or both)")
    if args.rerun_every < 1:
        raise ConfigError(f"--rerun-every {args.rerun_every}: expected an integer >= 1")
    if not (args.speed >= 0):
        raise ConfigError(f"--speed {args.speed:g}: expected a number >= 0 (0: as fast as possible)")
    if args.rrd is not None:
        check_writable(args.rrd)
    logs = [read_log(path) for path in args.log]
    for log in logs:
        log.plant_file = args.plant
    complete = all(log.complete for log in logs)
    report: dict[str, Any] = {"log": str(args.log[0]), "complete": complete,
                              "logs": [{"path": str(p), "complete": lg.complete,
                                        "recording": recording_name(lg)}
                                       for p, lg in zip(args.log, logs)]}
    if args.rrd is not None:
        t0 = __import__("time").perf_counter()
        cycles = replay_to_rrd(logs if len(logs) > 1 else logs[0], args.rrd)
        seconds = __import__("time").perf_counter() - t0
        report["rrd"] = {"path": str(args.rrd), "cycles": cycles, "bytes": args.rrd.stat().st_size,
                         "recordings": len(logs),
                         "cycles_per_second": cycles / seconds if seconds > 0 else None}
    if args.rerun_connect is not None:
        runs = [replay_live(log, args.rerun_connect, args.speed, args.rerun_every) for log in logs]
        report["live"] = runs[0] if len(runs) == 1 else {
            **runs[-1], **{k: sum(r[k] for r in runs) for k in ("sent", "dropped", "decimated",
                                                                "cycles", "wall_s")},
            "error": next((r["error"] for r in runs if r["error"]), None)}
    if args.json:
        emit(dumps(report))
    else:
        if "rrd" in report:
            r = report["rrd"]
            print(f"{r['path']}: {r['cycles']} cycles, {r['bytes']} bytes "
                  f"({r['cycles_per_second']:.0f} cycles/s)"
                  + (f", {r['recordings']} recordings: "
                     + "; ".join(x["recording"] for x in report["logs"])
                     if r["recordings"] > 1 else ""))
        if "live" in report:
            live = report["live"]
            print(f"streamed to {live['url']}: {live['sent']} rows sent, {live['dropped']} dropped, "
                  f"{live['decimated']} decimated in {live['wall_s']:.2f} s"
                  + (f" ({live['error']})" if live["error"] else ""))
    return EXIT_OK if complete else EXIT_LOG_DAMAGED


def cmd_plot(args: argparse.Namespace) -> int:
    from replay.log_reader import read_log
    from replay.plots import plot_logs

    logs = [read_log(p) for p in args.logs]
    for log in logs:
        log.plant_file = args.plant
    for path in plot_logs(logs, args.out):
        print(path)
    return _incomplete(logs)


def _incomplete(logs) -> int:
    """Exit 5 (after saying so) when a log read back was incomplete, else 0."""
    import sys

    cut = [log for log in logs if not log.complete]
    for log in cut:
        print(f"INCOMPLETE log {log.path}: {log.error}; what it holds was used", file=sys.stderr)
    return EXIT_LOG_DAMAGED if cut else EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from replay.compare import compare_logs, format_compare
    from replay.log_reader import read_log
    from telemetry.jsonsafe import dumps

    a, b = read_log(args.log_a), read_log(args.log_b)
    a.plant_file = b.plant_file = args.plant
    rows = compare_logs(a, b)
    if args.json:
        emit(dumps({"a": str(args.log_a), "b": str(args.log_b),
                     "rows": [{"quantity": k, "a": va, "b": vb} for k, va, vb in rows]}))
    else:
        print(format_compare(rows, _column_names(args.log_a, args.log_b)))
    if args.plot is not None:
        from replay.plots import plot_logs

        plot_logs([a, b], args.plot)
    return _incomplete([a, b])


def _column_names(a, b) -> tuple[str, str]:
    """Two tells-apart names of two log paths (:func:`_log_names`)."""
    first, second = _log_names([a, b])
    return first, second


def cmd_export(args: argparse.Namespace) -> int:
    from replay.export import export_log
    from replay.log_reader import read_log

    log = read_log(args.log)
    for path in export_log(log, args.out, args.format):
        print(path)
    return EXIT_OK if log.complete else EXIT_LOG_DAMAGED


def cmd_layout(args: argparse.Namespace) -> int:
    from replay.foxglove import layout_of
    from replay.log_reader import read_log
    from telemetry.foxglove_layout import dumps

    check_writable(args.out)
    log = read_log(args.log)
    args.out.write_text(dumps(layout_of(log)))
    print(args.out)
    return EXIT_OK if log.complete else EXIT_LOG_DAMAGED


def cmd_timing(args: argparse.Namespace) -> int:
    from replay.log_reader import read_log
    from replay.timing import format_timing, plot_timing, timing_report
    from telemetry.jsonsafe import dumps

    logs = [read_log(p) for p in args.logs]
    reports = [timing_report(log) for log in logs]
    names = _log_names(args.logs)
    figure = plot_timing(reports, names, args.plot) if args.plot is not None else None
    if args.json:
        emit(dumps({"logs": reports, **({"figure": figure} if figure else {})}))
    else:
        print(format_timing(reports, names))
        if figure:
            print(f"figure: {figure}")
    return _incomplete(logs)


def _log_names(paths) -> list[str]:
    """Short names that tell the logs apart: file names, or with their folders when two are
    the same (two runs' ``run.mcap``)."""
    names = [p.name for p in paths]
    if len(set(names)) == len(names):
        return names
    return [f"{p.parent.name}/{p.name}" for p in paths]
