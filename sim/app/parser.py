"""The argparse parser of the ``thetad`` command line (every command, flag and help text)."""

from __future__ import annotations

import argparse
from pathlib import Path

from config.flight_cli import add_flight_arguments, add_link_arguments
from fsw.laws.factory import CONTROLLERS
from sim.engine import hil_policy


DESCRIPTION = """thetad: a flight-software simulation of the finite-time θ-D suboptimal control
technique (with the FSDRE baseline), flight software against a separate truth simulator, every
cycle logged to MCAP. Run a scenario, study it (sweeps, Monte Carlo, faults), run it as two
processes over MAVLink, and read its logs back (inspect, verify, replay, plot, compare, export)."""

EPILOG = """examples:
  thetad run benchmark2d                 the seed's 2-D benchmark, Case I (θ-D)
  thetad run rlv --controller fsdre --name landing   the RLV landing, baseline law
  thetad inspect runs/landing/run.mcap   what that run's log holds
  thetad <command> --help                the options of one command

exit codes: 0 success, 2 bad input, 3 run aborted, 4 verify found a difference,
5 a damaged or incomplete log (what it holds is still reported), 130 / 143
interrupted (SIGINT / SIGTERM), 141 the output pipe was closed."""


class OneLineParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line (exit 2), not the whole usage text."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser(description: str | None = None) -> argparse.ArgumentParser:
    """The ``thetad`` parser (``description``: default :data:`DESCRIPTION`)."""
    parser = OneLineParser(prog="thetad", description=description or DESCRIPTION, epilog=EPILOG,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    run = sub.add_parser("run", help="run a scenario: flight software against the truth")
    run.add_argument("scenario", help="built-in name (see 'thetad scenarios'), a .toml or a plant .py")
    run.add_argument("--controller", choices=CONTROLLERS, help="control law (default: scenario's)")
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
                     help="where run products go (default: runs/<scenario>-<controller>-<config "
                          "id>, or runs/NAME with --name)")
    run.add_argument("--name", default=None, metavar="NAME",
                     help="name the run: its products go to runs/NAME")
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
    run.add_argument("--log-writer", choices=("auto", "process", "inline"), default="auto",
                     help="who writes the MCAP log: a log-writer process on the other core, or "
                          "the loop's own thread; auto (default): the process for runs of 2000 "
                          "rows (cycles x vehicles) or more, and for any run when one started "
                          "before the design is ready; the bytes are the same")

    design = sub.add_parser("design", help="design a gain table offline and write it")
    design.add_argument("scenario", help="built-in name, a .toml or a plant .py")
    design.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    design.add_argument("--out", type=Path, required=True, help="gain table file (.npz)")

    sweep = sub.add_parser("sweep", help="run a scenario over a grid of initial conditions")
    sweep.add_argument("scenario", help="built-in name, a .toml or a plant .py")
    sweep.add_argument("--vary", action="append", required=True, metavar="NAME=start:stop:count",
                       help="a swept quantity (repeatable: the full grid is run)")
    sweep.add_argument("--controller", choices=CONTROLLERS)
    sweep.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    sweep.add_argument("--out", type=Path, default=None,
                       help="output directory (default: runs/sweep-<scenario>)")
    sweep.add_argument("--force", action="store_true",
                       help="replace an earlier sweep's products in the output directory")
    sweep.add_argument("--json", action="store_true", help="print the table as one JSON object")

    insp = sub.add_parser("inspect", help="what a run log holds (channels, timing, outcomes)")
    insp.add_argument("log", type=Path, help="an MCAP log of a run (complete or cut)")
    insp.add_argument("--json", action="store_true")

    ver = sub.add_parser("verify", help="re-execute a run from its log and compare every command")
    ver.add_argument("log", type=Path, help="an MCAP log of a run (complete or cut)")
    ver.add_argument("--rtol", type=float, default=0.0, metavar="X",
                     help="compare to a relative tolerance X (a log made by another software "
                          "version); default 0: bit for bit")
    ver.add_argument("--plant", type=Path, metavar="FILE",
                     help="the user plant file of a log whose plant is not built in (checked "
                          "against the SHA-256 the log recorded; a log's own plant path is "
                          "never loaded)")
    ver.add_argument("--json", action="store_true")

    rep = sub.add_parser("replay", help="re-stream a log into Rerun (file or live viewer)")
    rep.add_argument("log", type=Path, nargs="+",
                     help="one or more MCAP logs of runs (complete or cut); several go into one "
                          "viewer as recordings of their own (θ-D beside FSDRE)")
    rep.add_argument("--rrd", type=Path, metavar="OUT.rrd", help="write a Rerun recording")
    rep.add_argument("--rerun-connect", metavar="URL",
                     help="stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    rep.add_argument("--speed", type=float, default=1.0, metavar="X",
                     help="live replay at X times simulated time (0: as fast as possible)")
    rep.add_argument("--rerun-every", type=int, default=1, metavar="N",
                     help="live replay: every N-th cycle")
    rep.add_argument("--plant", type=Path, metavar="FILE",
                     help="the user plant file of a log whose plant is not built in (checked "
                          "against the SHA-256 the log recorded; a log's own plant path is "
                          "never loaded)")
    rep.add_argument("--json", action="store_true")

    plot = sub.add_parser("plot", help="PNG figures of one or more logs (and their differences)")
    plot.add_argument("logs", type=Path, nargs="+", help="one or more MCAP logs (overlaid when "
                                                          "they are of the same plant)")
    plot.add_argument("--out", type=Path, required=True, help="output directory")
    plot.add_argument("--plant", type=Path, metavar="FILE",
                     help="the user plant file of a log whose plant is not built in (checked "
                          "against the SHA-256 the log recorded; a log's own plant path is "
                          "never loaded)")

    cmp_ = sub.add_parser("compare", help="side-by-side table of two logs")
    cmp_.add_argument("log_a", type=Path, help="the first MCAP log (column A)")
    cmp_.add_argument("log_b", type=Path, help="the second MCAP log (column B)")
    cmp_.add_argument("--plot", type=Path, metavar="DIR", help="also plot the differences into DIR")
    cmp_.add_argument("--plant", type=Path, metavar="FILE",
                     help="the user plant file of a log whose plant is not built in (checked "
                          "against the SHA-256 the log recorded; a log's own plant path is "
                          "never loaded)")
    cmp_.add_argument("--json", action="store_true")

    lay = sub.add_parser("layout", help="a Foxglove layout (states, commands, terms, timing) "
                                        "for a log")
    lay.add_argument("log", type=Path, help="an MCAP log of a run")
    lay.add_argument("--out", type=Path, required=True, help="layout file to write (.json)")

    exp = sub.add_parser("export", help="one table per channel of a log (CSV or Parquet)")
    exp.add_argument("log", type=Path, help="an MCAP log of a run (complete or cut)")
    exp.add_argument("--format", choices=("csv", "parquet"), default="csv")
    exp.add_argument("--out", type=Path, required=True, help="output directory")

    tim = sub.add_parser("timing", help="timing report of runs' logs: control steps against "
                                        "the budget, slips, lateness, round trips")
    tim.add_argument("logs", type=Path, nargs="+", metavar="LOG",
                     help="MCAP logs (a run's, a HIL flight process's); side by side")
    tim.add_argument("--plot", type=Path, default=None, metavar="FIG.png",
                     help="also draw the step-time histograms, the budgets marked")
    tim.add_argument("--json", action="store_true", help="print one JSON object")

    hil_fsw = sub.add_parser("hil-fsw", help="HIL flight process: answer MAVLink frames over UDP")
    add_flight_arguments(hil_fsw)
    hil_sim = sub.add_parser("hil-sim", help="HIL truth process: drive a hil-fsw over UDP in lockstep")
    hil_sim.add_argument("scenario", help="built-in name, a .toml or a plant .py")
    hil_sim.add_argument("--connect", default="127.0.0.1:14560", metavar="HOST:PORT",
                         help="the hil-fsw's UDP address")
    hil_sim.add_argument("--link", metavar="serial:PATH:BAUD", default=None,
                         help="drive the hil-fsw over a serial line instead of UDP")
    hil_demo = sub.add_parser("hil", help="demo: start hil-fsw and hil-sim on loopback, one command")
    hil_demo.add_argument("scenario", help="built-in name, a .toml or a plant .py")
    hil_demo.add_argument("--out-dir", type=Path, default=None,
                          help="where the gain table and the flight log go (default: "
                               "runs/<scenario>-<controller>-<config id>-hil)")
    hil_demo.add_argument("--name", default=None, metavar="NAME",
                          help="name the run: its products go to runs/NAME")
    hil_demo.add_argument("--compare", action="store_true",
                          help="also run in-process and report the differences")
    hil_demo.add_argument("--no-log", action="store_true",
                          help="do not write the flight process's log (<out-dir>/flight.mcap)")
    for p in (hil_fsw, hil_sim, hil_demo):
        add_link_arguments(p, CONTROLLERS)
    for p in (hil_sim, hil_demo):
        p.add_argument("--timeout", type=float, default=hil_policy.TIMEOUT_S, metavar="S",
                       help="lockstep: wait S seconds for each command before re-sending "
                            f"(default {hil_policy.TIMEOUT_S:g})")
        p.add_argument("--retries", type=int, default=hil_policy.RETRIES, metavar="N",
                       help="re-send a frame N times before aborting the run "
                            f"(default {hil_policy.RETRIES})")

    mc = sub.add_parser("campaign", help="Monte Carlo dispersion campaign: one table of N cases")
    mc.add_argument("scenario", nargs="?", help="(not with --resume)")
    mc.add_argument("--samples", type=int, default=None, metavar="N",
                    help="number of cases (required unless --resume)")
    mc.add_argument("--resume", type=Path, default=None, metavar="DIR",
                    help="finish an interrupted campaign: run only the cases missing from "
                         "DIR/rows.jsonl, with DIR's campaign.json, then write the products")
    mc.add_argument("--seed", type=int, default=0, metavar="S", help="campaign seed (default 0)")
    mc.add_argument("--force", action="store_true",
                    help="replace an earlier campaign in the output directory (its rows and "
                         "products are removed before the first case)")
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
    mc.add_argument("--controller", choices=CONTROLLERS)
    mc.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    mc.add_argument("--out", type=Path, default=None, help="output directory "
                                                           "(default: runs/campaign-<scenario>)")
    mc.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    mcc = sub.add_parser("campaign-case", help="re-run one campaign case with full logging")
    mcc.add_argument("campaign_dir", type=Path, help="a campaign's output folder")
    mcc.add_argument("case", type=int, help="the case number (0 … samples − 1)")
    mcc.add_argument("--out", type=Path, default=None, metavar="CASE.mcap",
                     help="MCAP log (default: <campaign_dir>/case-<N>.mcap)")
    mcc.add_argument("--json", action="store_true")

    camp = sub.add_parser("fault-campaign", help="a handful of faults x the scenarios: outcome table")
    camp.add_argument("--scenarios", default="benchmark2d,rlv,j2formation,consensus")
    camp.add_argument("--faults", default=None,
                      help="comma-separated (default: all of none, sensor_dropout, sensor_nan, "
                           "sensor_stale, sensor_bias, actuator_stuck, actuator_lost, cpu_overload)")
    camp.add_argument("--json", action="store_true")

    cert = sub.add_parser("certify", help="where the θ-D series converges over a state "
                          "envelope and every gain row (design time)")
    cert.add_argument("scenario", help="built-in name, a .toml or a plant .py")
    cert.add_argument("--box", metavar="NAME=LO:HI,...",
                      help="the envelope, e.g. x1=-10:10,x2=-10:10 (default: the scenario's "
                           "'envelope' table, else [-|x0|, |x0|] per state); states not named "
                           "are held at x0")
    cert.add_argument("--points", type=int, metavar="N",
                      help="grid points per varying axis (default: about 2500 in all)")
    cert.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    cert.add_argument("--out-dir", type=Path, default=None,
                      help="where certificate.npz and certificate.png go "
                           "(default: runs/certify-<scenario>)")
    cert.add_argument("--json", action="store_true", help="print one JSON summary object")
    sub.add_parser("scenarios", help="list the built-in scenarios")
    return parser
