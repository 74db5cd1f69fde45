"""Handlers of the hardware-in-the-loop commands: ``thetad hil-fsw``, ``hil-sim`` and ``hil``."""

from __future__ import annotations

import argparse

from sim.app import interrupt
from config.cli import (EXIT_OK, check_link_times, check_writable, emit, host_port,
                             overrides_of)


def _key(args: argparse.Namespace) -> bytes | None:
    """The signing key of ``--mavlink-key`` (None without it)."""
    from config.flight_cli import signing_key

    return signing_key(args.mavlink_key)


def _hil_output(args: argparse.Namespace, summary: dict) -> int:
    from telemetry.jsonsafe import dumps

    if args.json:
        emit(dumps(summary))
    else:
        h = summary["hil"]
        cost = summary["cost"]
        cost_text = (f"J = {cost:.6g}" if not isinstance(cost, list) else
                     "J = " + ", ".join(f"{c:.6g}" for c in cost) + " (per follower)")
        print(f"hil {summary['scenario']} / {summary['controller']}: {h['cycles']} cycles, "
              f"{cost_text}, {h['cycles_per_s']:.0f} cycles/s")
        print(f"  round trip median {h['rtt_median_us']:.0f} us (p99 {h['rtt_p99_us']:.0f}, "
              f"max {h['rtt_max_us']:.0f}), {h['retransmits']} re-sends")
        from sim.truth.outcomes import outcome_of

        row = outcome_of(summary).text_row(summary)
        if row is not None:
            print(f"  {row[0]}: {row[1]}")
        print(f"  link: {'MAVLink 2 signed (--mavlink-key)' if summary.get('signed') else 'unsigned'}"
              f" UDP on loopback, {summary.get('wire', 'float64')} fields")
        v = summary.get("vs_in_process")
        if v is not None:
            print(f"  vs in-process (float64): J {v['cost']:.6g}, relative difference "
                  f"{v['cost_rel_diff']:.2g}")
            print(f"    largest command difference {v['u_max_abs_diff']:.3g} "
                  f"({v['u_max_rel_diff']:.2g} relative), final state "
                  f"{v['final_state_max_abs_diff']:.3g}")
        for name, path in summary.get("products", {}).items():
            print(f"  {name}: {path}")
    return EXIT_OK


def cmd_hil_fsw(args: argparse.Namespace) -> int:
    """``thetad hil-fsw``: the flight process (:func:`config.flight_cli.run`, which
    ``thetad-fsw`` runs on its own)."""
    from config.flight_cli import run

    return run(args)


def cmd_hil_sim(args: argparse.Namespace) -> int:
    from sim.engine.hil import HilAborted, UdpLink, run_truth, serial_link
    from telemetry.jsonsafe import dumps
    from sim.engine.summary import summarize_hil
    from config.scenario import load_scenario

    from config.flight_cli import serial_of

    host, port = host_port("--connect", args.connect)
    check_link_times(args)
    scenario = load_scenario(args.scenario, overrides_of(args.overrides, args.controller))
    key = _key(args)
    serial = serial_of(args.link)
    link = UdpLink(host, port) if serial is None else serial_link(serial, args.wire)
    try:
        run = run_truth(scenario, link, args.timeout, args.retries, key=key, wire=args.wire,
                        pacing=args.pacing)
    except HilAborted as exc:             # the counts are printed on every exit
        if args.json:
            emit(dumps({"aborted": str(exc), "hil": exc.stats}), flush=True)
        raise
    finally:
        link.close()
    return _hil_output(args, summarize_hil(scenario, run))


def cmd_hil(args: argparse.Namespace) -> int:
    from sim.engine.run import design_for, run_scenario
    from sim.engine.hil import check_hil_scenario, compare_in_process, run_two_process
    from sim.engine.summary import summarize_hil
    from config.scenario import load_scenario
    from fsw.gains.table import save

    check_link_times(args)
    _key(args)                                # a bad key file is refused before any design
    scenario = load_scenario(args.scenario, overrides_of(args.overrides, args.controller))
    check_hil_scenario(scenario, args.wire)
    from config.assembly import default_out_dir

    out_dir = args.out_dir or default_out_dir(scenario, args.name, suffix="-hil")
    gains = out_dir / "gains.npz"
    check_writable(gains, "--out-dir", create=True)
    interrupt.doing("the gain-table design")
    save(design_for(scenario), gains)
    overrides = list(args.overrides) + ([f'controller="{args.controller}"'] if args.controller else [])
    flight_log = None if args.no_log else out_dir / "flight.mcap"
    interrupt.doing("the HIL run")
    interrupt.products(flight_log or out_dir, resume="both processes stopped")
    run = run_two_process(scenario, args.scenario, gains, overrides, args.timeout, args.retries,
                          flight_log=flight_log, key_file=args.mavlink_key, wire=args.wire,
                          pacing=args.pacing)
    summary = summarize_hil(scenario, run)
    summary["signed"] = args.mavlink_key is not None
    summary["wire"] = args.wire
    summary["products"] = {"gain table": str(gains),
                           **({"flight log": str(flight_log)} if flight_log else {})}
    if args.compare:
        if scenario.cfg.kind == "consensus":
            from sim.engine.formation_run import run_consensus

            reference = run_consensus(scenario, gains, design=False, outputs={})
        else:
            reference = run_scenario(scenario, gains, design=False)
        summary["vs_in_process"] = compare_in_process(run, reference)
    return _hil_output(args, summary)
