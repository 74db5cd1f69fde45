"""Handlers of ``thetad run``, ``thetad design`` and ``thetad scenarios``."""

from __future__ import annotations

import argparse
from pathlib import Path

from fsw.errors import ConfigError
from sim.app import interrupt
from config.cli import EXIT_OK, check_writable, emit, overrides_of


def cmd_run(args: argparse.Namespace) -> int:
    from sim.app.progress import LazyProgress
    from config.scenario import load_scenario
    from sim.engine.kinds import format_summary, run_and_summarize
    from sim.engine.run import outputs_of
    from telemetry.jsonsafe import dumps

    scenario = load_scenario(args.scenario, overrides_of(args.overrides, args.controller, args.rate,
                                                         args.budget_us, args.pacing, args.accel))
    from config.assembly import default_out_dir

    out_dir = args.out_dir or default_out_dir(scenario, args.name)
    log_path = None if args.no_log else (args.out or out_dir / "run.mcap")
    if log_path is not None:            # the products folder is created; a named file's is not
        check_writable(log_path, "--out" if args.out else "--out-dir", create=args.out is None)
    if args.flush_every < 1:
        raise ConfigError(f"--flush-every {args.flush_every}: expected an integer >= 1")
    if args.rrd is not None:
        check_writable(args.rrd, "--rrd")
    mavlink = args.mavlink
    if mavlink is not None:
        from telemetry.mavlink_commands import parse_output

        try:
            kind, target = parse_output(mavlink)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if kind == "tlog":
            check_writable(Path(target), "--mavlink")
    outputs = outputs_of(log_path, args.flush_every, mavlink, args.rerun_connect,
                         args.rerun_every, args.rrd, args.log_writer)
    gains = args.gains or out_dir / "gains.npz"
    if args.gains is None:
        check_writable(gains, "--out-dir", create=True)
    bar = None if args.json else LazyProgress(f"{scenario['scenario']}")
    logs = [p for p in (log_path, args.rrd) if p is not None]
    replaced = [str(p) for p in logs + ([] if args.gains else [gains]) if p.is_file()]
    progress = interrupt.LoopProgress(bar, logs)
    interrupt.doing("the gain-table design and boot" if args.gains is None else "the boot")
    try:
        summary = run_and_summarize(scenario, gains, design=args.gains is None,
                                    progress=progress, outputs=outputs)
    finally:
        if bar is not None:
            bar.close()
    interrupt.doing("the summary")
    if args.rrd is not None:
        summary["rrd"] = {"path": str(args.rrd), "bytes": args.rrd.stat().st_size,
                          "every": summary.get("log", {}).get("rrd", {}).get("every", 1)}
    summary["replaced"] = replaced              # an earlier run's products, now this run's
    emit(dumps(summary) if args.json else format_summary(scenario, summary)
         + (f"\nreplaced an earlier run's {', '.join(replaced)}" if replaced else ""))
    return EXIT_OK


def cmd_design(args: argparse.Namespace) -> int:
    from fsw.gains.table import save
    from sim.engine.run import design_for
    from config.scenario import load_scenario

    scenario = load_scenario(args.scenario, overrides_of(args.overrides))
    table = design_for(scenario)
    save(table, args.out)
    record = table.meta.get("filter")
    with_filter = (f", with the θ-D filter's table ({record['rows']} rows, "
                   f"{'converged' if record['converged'] else 'not converged'})"
                   if record else "")
    print(f"{args.out}: {table.describe_grid()}, {table.meta['unusable_cycles']} unusable"
          f"{with_filter}, hash {table.content_hash}")
    return EXIT_OK


def cmd_scenarios(_args: argparse.Namespace) -> int:
    from config.scenario import builtin_names, load_scenario

    names = builtin_names()
    width = max(len(n) for n in names)
    for name in names:                       # the name, then what it is (its description)
        print(f"{name:<{width}}  {load_scenario(name)['description']}")
    return EXIT_OK
