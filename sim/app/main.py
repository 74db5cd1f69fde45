"""The ``thetad`` command line: ``main`` parses (sim/app/parser.py), dispatches to the
commands (sim/app/commands/) and maps errors to exit codes. Every command and flag: ``thetad
--help``, ``thetad COMMAND --help`` and docs/cli.md.

Exit codes: 0 success, 2 bad input (configuration, plant file, gain table), 3 run aborted by a
fault (a lockstep peer that stopped answering, an abort from the other HIL process, a truth
that diverged, a log that could not be written, a campaign whose Dask cluster was lost), 4
verify found a differing command or estimate, 5 a log read short of a completed run (inspect, verify,
replay, plot, compare, export: what was complete is reported), 130 / 143 interrupted by SIGINT
/ SIGTERM, 141 the reader of stdout went away, 1 anything else (docs/cli.md).
"""

from __future__ import annotations

import sys
from typing import Sequence

from fsw.errors import ConfigError, GainTableError
from config.cli import (EXIT_BAD_INPUT, EXIT_LOG_DAMAGED, EXIT_OK, EXIT_RUN_ABORTED,
                             EXIT_VERIFY_MISMATCH)
from sim.app.parser import build_parser

__all__ = ["EXIT_BAD_INPUT", "EXIT_LOG_DAMAGED", "EXIT_OK", "EXIT_RUN_ABORTED",
           "EXIT_VERIFY_MISMATCH", "main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``thetad`` console script; returns the exit code."""
    args = build_parser().parse_args(argv)
    # imported after parsing: --help and usage errors load none of numpy, mcap or the laws
    from fsw.runtime.blas import pin_single_thread
    from replay.log_errors import LogError
    from sim.app.commands import hil, logs, run, studies
    from config.flight_process import FlightAborted
    from sim.engine.links import LockstepTimeout
    from sim.engine.loop import TruthDiverged
    from sim.studies.interruptions import CampaignInterrupted
    from telemetry.log_errors import LogWriteError

    pin_single_thread()
    handlers = {"run": run.cmd_run, "design": run.cmd_design, "sweep": studies.cmd_sweep,
                "inspect": logs.cmd_inspect, "verify": logs.cmd_verify, "export": logs.cmd_export,
                "plot": logs.cmd_plot, "layout": logs.cmd_layout, "replay": logs.cmd_replay, "compare": logs.cmd_compare,
                "timing": logs.cmd_timing,
                "hil-fsw": hil.cmd_hil_fsw, "hil-sim": hil.cmd_hil_sim, "hil": hil.cmd_hil,
                "fault-campaign": studies.cmd_fault_campaign, "campaign": studies.cmd_campaign,
                "campaign-case": studies.cmd_campaign_case, "scenarios": run.cmd_scenarios,
                "certify": studies.cmd_certify}
    import contextlib

    from config import cli as options
    from sim.app import interrupt
    from telemetry import signals as interrupts
    from telemetry.run_end import Interrupted

    previous_handlers = interrupts.install()      # SIGINT and SIGTERM raise, held in closes
    interrupt.reset()
    machine = getattr(args, "json", False) or args.command == "hil-fsw"
    try:
        if not machine:
            return handlers[args.command](args)
        # one JSON object on stdout: whatever else the command's code prints (a user plant's
        # print) goes to stderr; the handlers' own output goes through options.emit
        options._OUT = sys.stdout
        with contextlib.redirect_stdout(sys.stderr):
            return handlers[args.command](args)
    except (ConfigError, GainTableError, LogError) as exc:
        print(f"thetad: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (LockstepTimeout, LogWriteError, TruthDiverged, FlightAborted) as exc:
        print(f"thetad: run aborted: {exc}", file=sys.stderr)
        return EXIT_RUN_ABORTED
    except CampaignInterrupted as exc:
        print(f"thetad: {exc}; finish it with 'thetad campaign --resume DIR'", file=sys.stderr)
        return EXIT_RUN_ABORTED
    except (KeyboardInterrupt, Interrupted) as exc:
        line, code = interrupt.one_line(exc)
        print(line, file=sys.stderr)
        return code
    except BrokenPipeError:            # `thetad inspect LOG | head -1`: end quietly, as Unix
        _quiet_stdout()                # tools do (the shell's 141, SIGPIPE's)
        return EXIT_BROKEN_PIPE
    finally:
        options._OUT = None
        interrupts.restore(previous_handlers)    # an embedding program's own handlers back


#: Exit code of a command whose reader closed the pipe (128 + SIGPIPE).
EXIT_BROKEN_PIPE = 141


def _quiet_stdout() -> None:
    """Point stdout at /dev/null: the interpreter's last flush at exit must not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
