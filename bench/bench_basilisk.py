"""Whole-process wall time of the same J2 formation run in thetad and in Basilisk, in one run.

Both sides fly the chief and the deputy of seed 4.2 (docs/j2formation.md) in ECI under point
mass + J2 (μ = 398600.4418 km³/s², R_e = 6378.137 km, J2 = 1.08262668e-3), integrated by RK4 at
100 Hz (h = 0.01 s), with a 10 Hz flight-software module and 10 Hz recording, for ``--orbits``
chief periods (T = 5768.67 s), rounded to whole 0.1 s flight cycles as thetad rounds its horizon.

* **thetad**: ``thetad run j2formation --json --set 'horizon="<k>T"' --set rate=10
  --set truth_rate=100 --out <tmp>/run.mcap --out-dir <tmp>`` as a child process. It designs
  the θ-D gain table (one row per cycle), then runs the cycle loop: sensor (ECI → LVLH), the
  θ-D law (Xu–Wang flight model, 3 terms), 10 RK4 truth steps per cycle of both bodies plus the
  cost integrals, the deputy's command held in LVLH, and an MCAP record of every cycle.
  From its JSON summary: ``timing.loop_wall_s`` (the cycle loop alone) and, where the summary
  has it, ``timing.design_s`` (the gain-table design).
* **Basilisk** (PyPI ``bsk``): ``python bench/bench_basilisk.py --basilisk-only --orbits <k>``
  as a child process: two ``spacecraft.Spacecraft`` hubs (1 kg, translation and attitude states,
  ``svIntegratorRK4``) in a 0.01 s dynamics task, gravity from a custom body with a degree-2
  fully normalized spherical-harmonics field (C̄20 = −J2/√5, written to a temporary file),
  an ``extForceTorque`` effector on the deputy fed by ``cmdForceInertialInMsg``; a Python
  ``sysModel.SysModel`` flight module in a 0.1 s task that reads both ``scStateOutMsg`` and
  writes the deputy's command: a PD law holding the initial ECI offset of the deputy from the
  chief, a = −k_p(Δr − Δr₀) − k_d(Δv − Δv₀), k_p = 1e-6 s⁻², k_d = 2e-3 s⁻¹, its norm clipped to
  0.1 m/s² (θ-D's peak is 0.117 m/s²), held in ECI over the 0.1 s cycle; recorders of both
  states and of the command at 0.1 s. The command is a stand-in: this times the framework, not
  a control law.

Printed per side (medians over ``--repeats``): whole-process wall time (s, perf_counter around
the child), thetad's loop and design times (s), the child's peak RSS (MB, from ``os.wait4``:
per child, where ``getrusage(RUSAGE_CHILDREN)`` would give the largest child so far), and flight
cycles per wall second (whole process); thetad's log-writer process's own peak RSS (from its
summary: it is thetad's child, which ``os.wait4`` does not count); then the thetad/Basilisk
ratio of whole-process times.

Usage: python bench/bench_basilisk.py [--orbits 0.2] [--repeats 1] [--skip-thetad]
       [--skip-basilisk]; install Basilisk with pip install -e '.[bench]'.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PERIOD_S = 5768.67               # s: the chief's period T
MU_KM3_S2 = 398600.4418          # km³/s²
RE_KM = 6378.137                 # km
J2 = 1.08262668e-3
DYN_DT_S = 0.01                  # s: RK4 step (100 Hz)
FSW_DT_S = 0.1                   # s: flight module and recorders (10 Hz)
CHIEF = {"a_km": 6952.0, "e": 0.001, "i_deg": 97.7, "raan_deg": 0.0, "argp_deg": 0.0,
         "f_deg": 0.0}
DEPUTY = {"a_km": 6955.10, "e": 0.0046, "i_deg": 97.3847, "raan_deg": 0.2406,
          "argp_deg": 47.2196, "f_deg": 312.4508}
KP_S2 = 1e-6                     # 1/s²: PD stiffness of the stand-in flight module
KD_S = 2e-3                      # 1/s: PD damping
U_MAX_M_S2 = 0.1                 # m/s²: command norm limit
DEPUTY_MASS_KG = 1.0             # kg: so the force command (N) is the acceleration (m/s²)
REPO = Path(__file__).resolve().parents[1]
INSTALL_HINT = "pip install -e '.[bench]'"


def flight_cycles(orbits: float) -> int:
    """Number of 0.1 s flight cycles in ``orbits`` chief periods (rounded as thetad does)."""
    return round(orbits * PERIOD_S / FSW_DT_S)


def basilisk_available() -> bool:
    """True when the ``Basilisk`` package (PyPI ``bsk``) can be found by this interpreter."""
    return importlib.util.find_spec("Basilisk") is not None


# --- Basilisk side (runs in the child) ---------------------------------------------------

def _write_gravity_file(path: Path) -> None:
    """A degree-2 JPL-format gravity file (SI units, fully normalized): C̄00 = 1, C̄20 = −J2/√5."""
    rows = {(0, 0): 1.0, (2, 0): -J2 / math.sqrt(5.0)}
    lines = [f"{RE_KM * 1e3:.10E}, {MU_KM3_S2 * 1e9:.10E}, 0.0, 2, 2, 1, 0.0, 0.0"]
    lines += [f"{n}, {m}, {rows.get((n, m), 0.0):.15E}, 0.0, 0.0, 0.0"
              for n in range(3) for m in range(n + 1)]
    path.write_text("\n".join(lines) + "\n")


def _earth(factory, grav_file: Path):
    """A central custom body with this project's μ (m³/s²), R_e (m) and the degree-2 field."""
    body = factory.createCustomGravObject("earth_j2", MU_KM3_S2 * 1e9, radEquator=RE_KM * 1e3)
    body.isCentralBody = True
    body.useSphericalHarmonicsGravityModel(str(grav_file), 2)
    return body


def _initial_state(elements: dict) -> tuple[list[float], list[float]]:
    """ECI position (m) and velocity (m/s) from classical elements (km, degrees)."""
    from Basilisk.utilities import orbitalMotion

    oe = orbitalMotion.ClassicElements()
    oe.a, oe.e = elements["a_km"] * 1e3, elements["e"]
    oe.i, oe.Omega = math.radians(elements["i_deg"]), math.radians(elements["raan_deg"])
    oe.omega, oe.f = math.radians(elements["argp_deg"]), math.radians(elements["f_deg"])
    r, v = orbitalMotion.elem2rv(MU_KM3_S2 * 1e9, oe)
    return list(r), list(v)


def _spacecraft(tag: str, r_m: list[float], v_m_s: list[float]):
    """A 1 kg hub at ECI position ``r_m`` (m) and velocity ``v_m_s`` (m/s), integrated by RK4;
    returns (spacecraft, integrator)."""
    from Basilisk.simulation import spacecraft, svIntegrators

    sc = spacecraft.Spacecraft()
    sc.ModelTag = tag
    sc.hub.mHub = DEPUTY_MASS_KG
    sc.hub.r_CN_NInit, sc.hub.v_CN_NInit = r_m, v_m_s
    integrator = svIntegrators.svIntegratorRK4(sc)
    sc.setIntegrator(integrator)
    return sc, integrator


def _fsw_module(dr0: list[float], dv0: list[float]):
    """The 10 Hz Python flight module (a ``sysModel.SysModel``): PD (m/s²) holding the deputy's
    ECI offset from the chief at ``dr0`` (m), ``dv0`` (m/s)."""
    import numpy as np
    from Basilisk.architecture import messaging, sysModel

    class RelativePD(sysModel.SysModel):
        """Reads chief and deputy states, writes the deputy's inertial force command (N)."""

        def __init__(self) -> None:
            super().__init__()
            self.chiefInMsg = messaging.SCStatesMsgReader()
            self.deputyInMsg = messaging.SCStatesMsgReader()
            self.cmdOutMsg = messaging.CmdForceInertialMsg()
            self._payload = messaging.CmdForceInertialMsgPayload()
            self._dr0, self._dv0 = np.asarray(dr0), np.asarray(dv0)

        def Reset(self, CurrentSimNanos):
            self.cmdOutMsg.write(messaging.CmdForceInertialMsgPayload(), CurrentSimNanos,
                                 self.moduleID)

        def UpdateState(self, CurrentSimNanos):
            c, d = self.chiefInMsg(), self.deputyInMsg()
            dr = np.subtract(d.r_BN_N, c.r_BN_N) - self._dr0
            dv = np.subtract(d.v_BN_N, c.v_BN_N) - self._dv0
            u = -KP_S2 * dr - KD_S * dv
            norm = float(np.linalg.norm(u))
            if norm > U_MAX_M_S2:
                u *= U_MAX_M_S2 / norm
            self._payload.forceRequestInertial = (DEPUTY_MASS_KG * u).tolist()
            self.cmdOutMsg.write(self._payload, CurrentSimNanos, self.moduleID)

    return RelativePD()


def _tasks(sim) -> None:
    """Dynamics task at 0.01 s (process priority 2); flight and recorder tasks at 0.1 s (1)."""
    from Basilisk.utilities import macros

    dyn, fsw = sim.CreateNewProcess("dynamics", 2), sim.CreateNewProcess("fsw", 1)
    dyn.addTask(sim.CreateNewTask("dyn", macros.sec2nano(DYN_DT_S)))
    fsw.addTask(sim.CreateNewTask("fsw", macros.sec2nano(FSW_DT_S)))
    fsw.addTask(sim.CreateNewTask("log", macros.sec2nano(FSW_DT_S)))


def _vehicles(grav_file: Path) -> dict:
    """Earth, both hubs with the J2 field, the deputy's force effector, the initial ECI offset
    of the deputy from the chief (m, m/s)."""
    from Basilisk.simulation import extForceTorque
    from Basilisk.utilities import simIncludeGravBody

    factory = simIncludeGravBody.gravBodyFactory()
    earth = _earth(factory, grav_file)
    (r_c, v_c), (r_d, v_d) = _initial_state(CHIEF), _initial_state(DEPUTY)
    chief, chief_int = _spacecraft("chief", r_c, v_c)
    deputy, deputy_int = _spacecraft("deputy", r_d, v_d)
    factory.addBodiesTo(chief)
    factory.addBodiesTo(deputy)
    thrust = extForceTorque.ExtForceTorque()
    thrust.ModelTag = "deputyForce"
    deputy.addDynamicEffector(thrust)
    return {"factory": factory, "earth": earth, "chief": chief, "deputy": deputy,
            "thrust": thrust, "integrators": (chief_int, deputy_int),
            "dr0": [d - c for d, c in zip(r_d, r_c)], "dv0": [d - c for d, c in zip(v_d, v_c)]}


def _build(sim, grav_file: Path) -> dict:
    """Tasks, models, message links and recorders of the run; returns what must stay alive."""
    from Basilisk.utilities import macros

    _tasks(sim)
    parts = _vehicles(grav_file)
    chief, deputy, thrust = parts["chief"], parts["deputy"], parts["thrust"]
    module = _fsw_module(parts["dr0"], parts["dv0"])
    module.ModelTag = "relativePD"
    module.chiefInMsg.subscribeTo(chief.scStateOutMsg)
    module.deputyInMsg.subscribeTo(deputy.scStateOutMsg)
    thrust.cmdForceInertialInMsg.subscribeTo(module.cmdOutMsg)
    sim.AddModelToTask("dyn", thrust, 20)          # reads the command before the hubs step,
    sim.AddModelToTask("dyn", chief, 10)           # so the command written at t acts on
    sim.AddModelToTask("dyn", deputy, 10)          # [t, t + 0.01 s] (no one-step delay)
    sim.AddModelToTask("fsw", module)
    recorders = {name: msg.recorder(macros.sec2nano(FSW_DT_S)) for name, msg in
                 (("chief", chief.scStateOutMsg), ("deputy", deputy.scStateOutMsg),
                  ("cmd", module.cmdOutMsg))}
    for rec in recorders.values():
        sim.AddModelToTask("log", rec)
    return {**parts, "module": module, "recorders": recorders}


def run_basilisk(orbits: float) -> dict:
    """Build and run the Basilisk simulation; returns the figures (s, counts, m) as a dict."""
    t0 = time.perf_counter()
    import numpy as np
    from Basilisk import __version__ as bsk_version
    from Basilisk.architecture import bskLogging
    from Basilisk.utilities import SimulationBaseClass, macros

    bskLogging.setDefaultLogLevel(bskLogging.BSK_WARNING)
    t_import = time.perf_counter()
    cycles = flight_cycles(orbits)
    with tempfile.TemporaryDirectory() as tmp:
        grav_file = Path(tmp) / "earth_j2_degree2.csv"
        _write_gravity_file(grav_file)
        sim = SimulationBaseClass.SimBaseClass()
        parts = _build(sim, grav_file)
        sim.InitializeSimulation()
    sim.ConfigureStopTime(macros.sec2nano(cycles * FSW_DT_S))
    t_setup = time.perf_counter()
    sim.ExecuteSimulation()
    t_run = time.perf_counter()
    rec = parts["recorders"]
    r_c, r_d = np.asarray(rec["chief"].r_BN_N), np.asarray(rec["deputy"].r_BN_N)
    u = np.linalg.norm(np.asarray(rec["cmd"].forceRequestInertial), axis=1) / DEPUTY_MASS_KG
    return {"bsk_version": bsk_version, "cycles": cycles,
            "rk4_steps": round(cycles * FSW_DT_S / DYN_DT_S), "samples": int(len(r_c)),
            "sim_time_s": float(rec["chief"].times()[-1]) * 1e-9,
            "final_separation_m": float(np.linalg.norm(r_d[-1] - r_c[-1])),
            "chief_final_radius_m": float(np.linalg.norm(r_c[-1])),
            "u_max_m_s2": float(u.max()), "import_s": t_import - t0,
            "setup_s": t_setup - t_import, "execute_s": t_run - t_setup,
            "extract_s": time.perf_counter() - t_run}


# --- measuring children ------------------------------------------------------------------

def timed_child(cmd: list[str]) -> dict:
    """Run ``cmd``; returns wall (s, perf_counter around the whole child), its own peak RSS
    (MB, Linux ru_maxrss in KiB, from ``os.wait4``), its return code and stdout/stderr."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=REPO)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return {"wall_s": wall, "rss_mb": usage.ru_maxrss / 1024.0, "rc": proc.returncode,
                "stdout": out.read().decode(errors="replace"),
                "stderr": err.read().decode(errors="replace")}


def _last_json(text: str) -> dict:
    """The last line of ``text`` that parses as a JSON object."""
    for line in reversed(text.strip().splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise ValueError("no JSON object in the child's output")


def _thetad_exe() -> str:
    """The ``thetad`` console script next to this interpreter, else the one on PATH."""
    beside = Path(sys.executable).parent / "thetad"
    found = str(beside) if beside.exists() else shutil.which("thetad")
    if not found:
        raise SystemExit("thetad is not installed in this interpreter's environment "
                         "(pip install -e .)")
    return found


def measure_thetad(orbits: float) -> dict:
    """One thetad child run; wall and RSS of the process, loop and design times (s)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [_thetad_exe(), "run", "j2formation", "--json",
               "--set", f'horizon="{orbits!r}T"', "--set", "rate=10", "--set", "truth_rate=100",
               "--out", str(Path(tmp) / "run.mcap"), "--out-dir", tmp]
        child = timed_child(cmd)
    if child["rc"] != 0:
        raise SystemExit(f"thetad failed (exit {child['rc']}):\n{child['stderr'][-2000:]}")
    summary = _last_json(child["stdout"])
    timing = summary["timing"]
    return {"wall_s": child["wall_s"], "rss_mb": child["rss_mb"],
            "loop_s": timing["loop_wall_s"], "design_s": timing.get("design_s"),
            "cycles": summary["cycles"], "truth_substeps": summary.get("truth_substeps"),
            "writer": summary.get("log", {}).get("writer"),
            "writer_rss_mb": summary.get("log", {}).get("writer_peak_rss_mb")}


def measure_basilisk(orbits: float) -> dict:
    """One Basilisk child run (``--basilisk-only``); wall and RSS of the process, its figures."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--basilisk-only",
           "--orbits", repr(orbits)]
    child = timed_child(cmd)
    if child["rc"] != 0:
        raise SystemExit(f"Basilisk child failed (exit {child['rc']}):\n"
                         f"{child['stderr'][-2000:]}")
    return {"wall_s": child["wall_s"], "rss_mb": child["rss_mb"], **_last_json(child["stdout"])}


# --- report ------------------------------------------------------------------------------

def _median(runs: list[dict], key: str):
    """Median of ``key`` over the runs, or None when a run lacks it."""
    values = [r.get(key) for r in runs]
    return None if any(v is None for v in values) else statistics.median(values)


def _fmt(value, spec: str = ".2f") -> str:
    """``value`` formatted by ``spec``, or "n/a" for None."""
    return "n/a" if value is None else format(value, spec)


def _row(side: str, runs: list[dict], loop: bool) -> str:
    """One table row: medians of wall (s), loop and design (s, thetad), RSS (MB), cycles/s."""
    wall, cycles = _median(runs, "wall_s"), runs[0]["cycles"]
    loop_s = _fmt(_median(runs, "loop_s")) if loop else "-"
    design_s = _fmt(_median(runs, "design_s")) if loop else "-"
    return (f"{side:<9} {wall:>11.2f} {loop_s:>8} {design_s:>9} {_median(runs, 'rss_mb'):>12.1f} "
            f"{cycles:>7d} {cycles / wall:>9.0f}")


def report(orbits: float, thetad: list[dict], basilisk: list[dict]) -> None:
    """Print the table (medians over the repeats) and the whole-process ratio."""
    n = max(len(thetad), len(basilisk))
    print(f"J2 formation, {orbits:g} T = {flight_cycles(orbits) * FSW_DT_S:g} s simulated: "
          f"10 Hz flight module, RK4 at 100 Hz, 10 Hz recording; median of {n} run(s)")
    print(f"{'side':<9} {'whole s':>11} {'loop s':>8} {'design s':>9} {'peak RSS MB':>12} "
          f"{'cycles':>7} {'cycles/s':>9}")
    if thetad:
        print(_row("thetad", thetad, loop=True))
    if basilisk:
        print(_row("Basilisk", basilisk, loop=False))
    if thetad and thetad[0].get("writer") == "process":
        print(f"thetad's MCAP log written by its log-writer process (the other core): peak RSS "
              f"{_fmt(_median(thetad, 'writer_rss_mb'), '.1f')} MB, beside the flight and truth "
              f"process's above")
    if basilisk:
        b = basilisk[0]
        print(f"Basilisk {b['bsk_version']}: import {_median(basilisk, 'import_s'):.2f} s, "
              f"setup {_median(basilisk, 'setup_s'):.2f} s, ExecuteSimulation "
              f"{_median(basilisk, 'execute_s'):.2f} s ({b['rk4_steps']} RK4 steps x 2 "
              f"spacecraft, {b['cycles']} module calls, {b['samples']} samples per recorder)")
    if thetad and basilisk:
        ratio = _median(thetad, "wall_s") / _median(basilisk, "wall_s")
        print(f"ratio thetad/Basilisk (whole process): {ratio:.2f}")


def _arguments() -> argparse.Namespace:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--orbits", type=float, default=0.2,
                        help="simulated time in chief periods T = 5768.67 s (default 0.2)")
    parser.add_argument("--repeats", type=int, default=1, help="runs per side (medians if > 1)")
    parser.add_argument("--skip-thetad", action="store_true")
    parser.add_argument("--skip-basilisk", action="store_true")
    parser.add_argument("--basilisk-only", action="store_true",
                        help="(child) run the Basilisk side here and print one JSON line")
    return parser.parse_args()


def main() -> None:
    args = _arguments()
    if args.basilisk_only:
        print(json.dumps(run_basilisk(args.orbits)))
        return
    do_basilisk = not args.skip_basilisk
    if do_basilisk and not basilisk_available():
        print(f"Basilisk (PyPI bsk) is not importable here: install it with {INSTALL_HINT}; "
              "running the thetad side only.")
        do_basilisk = False
    thetad, basilisk = [], []
    for _ in range(max(1, args.repeats)):            # interleaved, so drift hits both sides
        if not args.skip_thetad:
            thetad.append(measure_thetad(args.orbits))
        if do_basilisk:
            basilisk.append(measure_basilisk(args.orbits))
    if thetad or basilisk:
        report(args.orbits, thetad, basilisk)


if __name__ == "__main__":
    main()
