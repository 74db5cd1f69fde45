"""The flight process's command line: ``thetad hil-fsw`` and the flight program on its own,
``python -m config.flight_cli`` (the ``thetad-fsw`` console script), which imports nothing of
the simulator (:mod:`config.flight_process`).

The options are defined here once: ``thetad``'s parser takes them from
:func:`add_flight_arguments` and :func:`add_link_arguments`, and both entry points run
:func:`run`. Nothing heavy is imported before the arguments are parsed (``--help`` loads no
numpy).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

WIRES = ("float64", "float32")


def add_link_arguments(p: argparse.ArgumentParser, controllers: Sequence[str]) -> None:
    """The options both sides of a HIL link take (``controllers``: the law names)."""
    p.add_argument("--mavlink-key", type=Path, default=None, metavar="FILE",
                   help="sign every MAVLink frame with the key of FILE (SHA-256 of its "
                        "bytes) and drop unsigned or badly signed ones; same file on both")
    p.add_argument("--controller", choices=controllers)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument("--pacing", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep (the truth waits for each command; the default) or realtime "
                        "(the truth runs on the wall clock, at the scenario's accel, and does "
                        "not wait: a late command is a deadline miss); same on both sides")
    p.add_argument("--wire", choices=WIRES, default="float64",
                   help="what the link carries: float64 (thetad's MAVLink dialect: the run "
                        "is the in-process run bit for bit; the default) or float32 (the "
                        "standard ODOMETRY and HIL_ACTUATOR_CONTROLS); same on both sides")


def add_flight_arguments(p: argparse.ArgumentParser) -> None:
    """The flight process's own options."""
    p.add_argument("scenario", help="the scenario the truth process runs")
    p.add_argument("--gains", type=Path, required=True, help="gain table to boot from")
    p.add_argument("--listen", default="127.0.0.1:14560", metavar="HOST:PORT",
                   help="UDP address to bind (port 0: a free one, printed on stdout)")
    p.add_argument("--idle-timeout", type=float, default=10.0, metavar="S",
                   help="abort when no frame arrives for S seconds")
    p.add_argument("--out", type=Path, default=None, metavar="FLIGHT.mcap",
                   help="the flight process's own MCAP log (what it saw and did)")
    p.add_argument("--link", metavar="serial:PATH:BAUD", default=None,
                   help="serve on a serial line instead of UDP (e.g. serial:/dev/ttyUSB0:921600)")
    p.add_argument("--peer", metavar="HOST:PORT", default=None,
                   help="only this truth address drives the flight process (default: the "
                        "first that completes the handshake)")
    p.add_argument("--cpu", type=int, default=None, metavar="N",
                   help="pin the flight process to CPU N (Linux: sched_setaffinity)")
    p.add_argument("--slow-us", type=float, default=0.0, metavar="US",
                   help="a deliberately slowed flight computer: busy-wait US µs inside every "
                        "control step (to see a realtime run's deadline misses)")


def signing_key(path: Path | None) -> bytes | None:
    """The signing key of ``--mavlink-key`` (None without it); ConfigError naming the file."""
    from fsw.errors import ConfigError
    from telemetry.mavlink_hil import load_key

    if path is None:
        return None
    try:
        return load_key(path)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def serial_of(link: str | None) -> tuple[str, int] | None:
    """(path, baud) of ``--link serial:PATH:BAUD`` (None: UDP); ConfigError naming it."""
    from fsw.errors import ConfigError
    from telemetry.mavlink_stream import parse_serial

    if link is None:
        return None
    try:
        return parse_serial(link)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def pin_to_cpu(cpu: int | None) -> list[int] | None:
    """Pin this process to CPU ``cpu`` (None: not pinned); returns the CPUs it may run on."""
    import os

    from fsw.errors import ConfigError

    if cpu is None:
        return None
    available = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    if not hasattr(os, "sched_setaffinity"):
        raise ConfigError(f"--cpu {cpu}: this system cannot pin a process to a CPU")
    if cpu not in available:
        raise ConfigError(f"--cpu {cpu}: not one of this process's CPUs {available}")
    os.sched_setaffinity(0, {cpu})
    return sorted(os.sched_getaffinity(0))


def format_stats(stats: dict) -> str:
    """The flight process's counts in words (``--json`` prints them as one object)."""
    lines = [f"hil-fsw: {stats.get('cycles', 0)} cycles stepped"
             + (f", aborted: {stats['aborted']}" if stats.get("aborted") else "")]
    if "step_median_us" in stats:
        lines.append(f"  control step median {stats['step_median_us']:.1f} us, p99 "
                     f"{stats['step_p99_us']:.1f} us, max {stats['step_max_us']:.1f} us")
    lines.append(f"  repeated frames {stats.get('repeated_frames', 0)}, stale "
                 f"{stats.get('stale_frames', 0)}, bad {stats.get('bad_frames', 0)}, "
                 f"unexpected messages {stats.get('unexpected_messages', 0)}"
                 + (f", skipped cycles {stats['skipped_cycles']}"
                    if "skipped_cycles" in stats else ""))
    dropped = stats.get("dropped") or {}
    if dropped:
        lines.append("  dropped: " + ", ".join(f"{k} {v}" for k, v in dropped.items()))
    if stats.get("cpus"):
        lines.append(f"  pinned to CPU {', '.join(map(str, stats['cpus']))}")
    log = stats.get("log")
    if isinstance(log, dict) and log.get("path"):
        lines.append(f"  flight log: {log['path']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Serve the truth until it powers off (:func:`config.flight_process.serve_flight`), then
    print the counts (``--json``: one object); the counts are printed on every exit."""
    from config.cli import EXIT_OK, check_writable, emit, host_port, overrides_of
    from config.flight_process import FlightAborted, serve_flight
    from config.scenario import load_scenario
    from fsw.errors import ConfigError
    from telemetry.jsonsafe import dumps

    host, port = host_port("--listen", args.listen)
    if not args.idle_timeout > 0:
        raise ConfigError(f"--idle-timeout {args.idle_timeout:g}: expected a positive number of s")
    scenario = load_scenario(args.scenario, overrides_of(args.overrides, args.controller))
    if args.out is not None:
        check_writable(args.out)
    peer = host_port("--peer", args.peer) if args.peer is not None else None
    key = signing_key(args.mavlink_key)
    serial = serial_of(args.link)
    cpus = pin_to_cpu(args.cpu)
    if not 0.0 <= args.slow_us <= 1e6:
        raise ConfigError(f"--slow-us {args.slow_us:g}: expected 0 to 1e6 µs")
    try:
        stats = serve_flight(scenario, args.gains, host, port, args.idle_timeout,
                             ready=lambda p: emit(f"listening on {host}:{p}", flush=True),
                             log_path=args.out, key=key, peer=peer, wire=args.wire,
                             realtime=args.pacing == "realtime",
                             slow_ns=int(args.slow_us * 1e3), serial=serial)
    except FlightAborted as exc:
        emit(dumps(exc.stats) if args.json else format_stats(exc.stats), flush=True)
        raise
    if cpus is not None:
        stats["cpus"] = cpus
    emit(dumps(stats) if args.json else format_stats(stats), flush=True)
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """The flight program on its own: parse, pin BLAS to one thread, serve; exit 0 on the
    truth's POWEROFF, 2 on bad input, 3 when aborted, 130 on an interrupt (one line each)."""
    from fsw.laws.factory import CONTROLLERS

    parser = argparse.ArgumentParser(prog="thetad-fsw", description=(
        "the HIL flight process: the flight software behind the MAVLink link (the same as "
        "'thetad hil-fsw', importing nothing of the simulator)"))
    add_flight_arguments(parser)
    add_link_arguments(parser, CONTROLLERS)
    args = parser.parse_args(argv)
    import contextlib

    from config import cli
    from config.flight_process import FlightAborted
    from fsw.errors import ConfigError, GainTableError
    from fsw.runtime.blas import pin_single_thread
    from telemetry import signals
    from telemetry.log_errors import LogWriteError
    from telemetry.run_end import Interrupted

    pin_single_thread()
    previous = signals.install()
    cli._OUT = sys.stdout                    # one JSON object on stdout, the rest on stderr
    try:
        with contextlib.redirect_stdout(sys.stderr):
            return run(args)
    except (ConfigError, GainTableError) as exc:
        print(f"thetad-fsw: error: {exc}", file=sys.stderr)
        return cli.EXIT_BAD_INPUT
    except (FlightAborted, LogWriteError) as exc:
        print(f"thetad-fsw: run aborted: {exc}", file=sys.stderr)
        return cli.EXIT_RUN_ABORTED
    except (KeyboardInterrupt, Interrupted):
        print("thetad-fsw: interrupted", file=sys.stderr)
        return 130
    finally:
        cli._OUT = None
        signals.restore(previous)


if __name__ == "__main__":
    sys.exit(main())
