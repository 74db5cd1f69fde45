"""Argument checks and helpers shared by the command handlers (``thetad`` and the flight
process, :mod:`config.flight_process`), and the exit codes."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from fsw.errors import ConfigError

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_RUN_ABORTED = 3
EXIT_VERIFY_MISMATCH = 4
EXIT_LOG_DAMAGED = 5


#: Where machine-readable output goes (``--json`` objects, hil-fsw's ``listening on`` line):
#: the real standard output, saved by the command's main (:func:`sim.app.main.main`) while everything else a
#: command's code prints (a user plant's ``print``) goes to standard error.
_OUT = None


def emit(text: str, flush: bool = False) -> None:
    """Print ``text`` on the command's standard output (see :data:`_OUT`)."""
    print(text, file=_OUT or sys.stdout, flush=flush)


def overrides_of(items: Sequence[str], controller: str | None = None, rate_hz: float | None = None,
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


def check_writable(path: Path, flag: str = "--out", create: bool = False) -> None:
    """Refuse an output path that cannot be written, before the run starts: a folder, a
    symbolic link (products are never written through one), an unwritable or missing folder,
    a name the file system refuses. ``create``: the folder is the command's own default
    (``runs/…``) and is created; a folder the user named must exist."""
    import os

    parent = path.parent if str(path.parent) else Path(".")
    try:
        if create:
            parent.mkdir(parents=True, exist_ok=True)
        elif not parent.is_dir():
            raise ConfigError(f"{flag} {path}: the folder '{parent}' does not exist")
        if path.is_symlink():
            raise ConfigError(f"{flag} {path}: a symbolic link (to '{os.readlink(path)}'); "
                              f"products are never written through one: remove it or choose "
                              f"another path")
        if path.is_dir() or not os.access(parent, os.W_OK) or (path.exists()
                                                              and not os.access(path, os.W_OK)):
            raise ConfigError(f"{flag} {path}: not a writable file path")
    except OSError as exc:                 # a name the file system refuses (too long …)
        raise ConfigError(f"{flag} {path}: {exc.strerror or exc}") from None


def check_name(flag: str, name: str) -> str:
    """``name`` when it is a single folder name (:func:`config.scenario.is_safe_name`), else a
    ConfigError naming it."""
    from config.scenario import SAFE_NAME_WORDS, is_safe_name

    if not is_safe_name(name):
        raise ConfigError(f"{flag} {name!r}: expected {SAFE_NAME_WORDS}, not a path")
    return name


def host_port(flag: str, value: str) -> tuple[str, int]:
    host, _, port = value.rpartition(":")
    if not host or not port.isdigit() or int(port) > 65535:
        raise ConfigError(f"{flag} {value!r}: expected HOST:PORT (port 0-65535)")
    return host, int(port)


def check_link_times(args: argparse.Namespace) -> None:
    if not args.timeout > 0:
        raise ConfigError(f"--timeout {args.timeout:g}: expected a positive number of seconds")
    if args.retries < 0:
        raise ConfigError(f"--retries {args.retries}: expected an integer >= 0")
