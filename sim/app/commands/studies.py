"""Study handlers: ``thetad sweep``, ``campaign``, ``campaign-case``, ``fault-campaign`` and
``certify``."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from fsw.errors import ConfigError
from sim.app import interrupt, products
from config.cli import EXIT_OK, check_writable, emit, overrides_of


def cmd_sweep(args: argparse.Namespace) -> int:
    import json as _json

    from rich.console import Console
    from rich.table import Table

    from sim.app.progress import LazyProgress
    from config.scenario import load_scenario
    from sim.studies.sweep import outcome_columns, parse_vary, plot_sweep, run_sweep
    from telemetry.jsonsafe import dumps, to_jsonable

    overrides = overrides_of(args.overrides, args.controller)
    base = load_scenario(args.scenario, overrides)
    axes = [parse_vary(text, base["sweep_aliases"]) for text in args.vary]
    out_dir = args.out or Path("runs") / f"sweep-{base['scenario']}"
    check_writable(out_dir / "sweep.json", "--out", create=True)
    replaced = products.clear_or_refuse(out_dir, SWEEP_PRODUCTS, args.force, "sweep")
    bar = None if args.json else LazyProgress(f"sweep {base['scenario']}", after_s=0.0)
    progress = interrupt.StudyProgress(bar)
    progress(0, math.prod(len(a.values) for a in axes))
    interrupt.products(out_dir)
    try:
        cases = run_sweep(args.scenario, axes, overrides, out_dir, progress)
    finally:
        if bar is not None:
            bar.close()
    rows = [{**case.inputs, **outcome_columns(case.summary)} for case in cases]
    plot_cfg = base["sweep_plot"]
    figure = out_dir / "sweep.png" if plot_cfg else None
    report = {"scenario": base["scenario"], "controller": base["controller"],
              "axes": [{"name": a.name, "key": a.key, "index": a.index, "unit": a.unit,
                        "values": list(a.values)} for a in axes],
              "cases": rows, "figure": str(figure) if figure else None,
              "success_rate": (sum(bool(r.get("ok")) for r in rows) / len(rows)
                               if rows and "ok" in rows[0] else None),
              "replaced": replaced}
    with products.written_together(out_dir) as staging:      # the table and figure together
        if plot_cfg:
            plot_sweep(cases, staging / "sweep.png", plot_cfg.get("x", "t"),
                       list(plot_cfg.get("y", [])),
                       f"{base['scenario']} / {base['controller']}: " +
                       ", ".join(f"{a.name} swept" for a in axes))
        (staging / "sweep.json").write_text(_json.dumps(to_jsonable(report), indent=1))
    if args.json:
        emit(dumps(report))
        return EXIT_OK
    from rich import box

    from sim.engine.summary import text_width

    table = Table(title=f"sweep {base['scenario']} / {base['controller']} ({len(rows)} cases)",
                  box=box.SIMPLE_HEAD)
    shown = [c for c in rows[0] if not c.startswith("rms_err_")]   # (in sweep.json: too wide)
    for col in shown:                    # a narrow terminal folds a cell, never cuts it
        table.add_column(col, justify="right", overflow="fold")
    for row in rows:
        table.add_row(*(f"{row[c]:.5g}" if isinstance(row[c], float) else str(row[c])
                        for c in shown))
    Console(highlight=False, width=text_width()).print(table)
    print(f"written: {out_dir / 'sweep.json'}" + (f", {figure}" if figure else "")
          + (f" (replaced an earlier sweep's {len(replaced)} files)" if replaced else ""))
    return EXIT_OK


#: What a sweep writes in its folder (and what ``--force`` replaces).
SWEEP_PRODUCTS = ("gains-*.npz", "sweep.json", "sweep.png")
#: What a campaign writes in its folder.
CAMPAIGN_PRODUCTS = ("rows.jsonl", "campaign.json", "cases.parquet", "summary.json", "*.png")


def cmd_campaign(args: argparse.Namespace) -> int:
    from sim.studies.campaign import (CampaignLock, CampaignSpec, check_campaign, run_campaign,
                                      save_spec, spec_of, summarize_campaign, write_products)
    from sim.app.progress import LazyProgress
    from telemetry.jsonsafe import dumps

    if args.workers < 0:
        raise ConfigError(f"--workers {args.workers}: expected an integer >= 0")
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    if args.resume is not None:
        if (args.scenario is not None or args.samples is not None or args.disperse
                or args.overrides or args.controller or args.seed or args.design_per_case):
            raise ConfigError("--resume DIR takes the campaign from DIR/campaign.json: give no "
                              "scenario, --samples, --disperse, --set, --controller, --seed or "
                              "--design-per-case")
        out_dir = args.resume
        spec = spec_of(out_dir)
    else:
        if args.scenario is None or args.samples is None:
            raise ConfigError("campaign: give SCENARIO and --samples N (or --resume DIR)")
        overrides = overrides_of(args.overrides, args.controller)
        spec = CampaignSpec(args.scenario, args.samples, args.seed, list(args.disperse),
                            overrides, args.design_per_case)
        out_dir = args.out or Path("runs") / f"campaign-{Path(args.scenario).stem}"
        check_campaign(spec, args.batch)     # before anything of an earlier campaign is touched
        check_writable(out_dir / "summary.json", "--out", create=True)
        if not args.force:                   # an earlier campaign there: refused, untouched
            products.clear_or_refuse(out_dir, CAMPAIGN_PRODUCTS, False, "campaign")
    replaced: list[str] = []
    with CampaignLock(out_dir):              # one process runs a campaign directory at a time
        if args.resume is None:             # a new campaign starts from no rows, no products
            replaced = products.clear_or_refuse(out_dir, CAMPAIGN_PRODUCTS, True, "campaign")
            save_spec(out_dir, spec)         # first: an interrupted campaign can be resumed
        bar = None if args.json else LazyProgress(f"campaign {spec.scenario}")
        progress = interrupt.StudyProgress(bar)
        interrupt.doing("the nominal design and the first cases")
        interrupt.products(out_dir, resume=f"finish it with 'thetad campaign --resume {out_dir}'")
        try:
            rows = run_campaign(spec, args.workers, args.scheduler, progress, args.batch, out_dir)
        finally:
            if bar is not None:
                bar.close()
        summary = summarize_campaign(spec, rows)
        summary["replaced"] = replaced
        with products.written_together(out_dir) as staging:   # every product, or none
            written = write_products(staging, spec, rows, summary)
        summary["products"] = [str(out_dir / p.name) for p in written]
    if args.json:
        emit(dumps(summary))
    else:
        failed = summary["failed_cases"]
        failed_text = ("none failed" if not failed else "failed cases: "
                       + ", ".join(str(c) for c in failed[:20]) + (" …" if len(failed) > 20 else ""))
        print(f"{summary['scenario']}: {summary['samples']} cases, {summary['accepted']} accepted "
              f"({summary['success_rate']:.1%}), {summary['errors']} errors; {failed_text}")
        for key, p in summary["percentiles"].items():
            print(f"  {key:<12} " + "  ".join(f"{k} {v:.4g}" for k, v in p.items()))
        consistency = summary.get("consistency")
        if consistency:
            low, high = consistency["band_95"]
            print(f"  consistency  mean NEES over the cases {consistency['nees_ensemble_mean']:.3g}"
                  f" (band {low:.3g}–{high:.3g} for {consistency['states']} states): "
                  f"{consistency['in_band']:.0%} of {consistency['cycles']} cycles in the band, "
                  f"{consistency['below_band']:.0%} below, {consistency['above_band']:.0%} above")
        print(f"  products in {out_dir}/")
    return EXIT_OK


def check_scheduler(address: str) -> None:
    """Refuse a Dask scheduler address that is not one (before anything is written)."""
    from distributed.comm import parse_address
    from distributed.comm.addressing import parse_host_port

    try:
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls", "ws", "wss"):
            parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"--scheduler {address!r}: not a Dask scheduler address ({exc}); "
                          f"expected e.g. tcp://HOST:8786") from None


def cmd_campaign_case(args: argparse.Namespace) -> int:
    from sim.studies.campaign import rerun_case
    from telemetry.jsonsafe import dumps

    log = args.out or args.campaign_dir / f"case-{args.case}.mcap"
    check_writable(log)
    row = rerun_case(args.campaign_dir, args.case, log)
    row["log"] = str(log)
    emit(dumps(row) if args.json else "\n".join(f"{k}: {v}" for k, v in row.items()))
    return EXIT_OK


def cmd_fault_campaign(args: argparse.Namespace) -> int:
    from sim.studies.fault_campaign import CAMPAIGN_FAULTS, run_campaign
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
        emit(dumps({"rows": rows}))
        return EXIT_OK
    print("| scenario | fault | window s | accepted | outcome | degradation (cycles) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        window = "-" if not r["window_s"] else f"{r['window_s'][0]:g}–{r['window_s'][1]:g}"
        print(f"| {r['scenario']} | {r['fault']} | {window} | {'yes' if r['accepted'] else 'NO'} "
              f"| {r['outcome']} | {r['degradation']} |")
    return EXIT_OK


def cmd_certify(args: argparse.Namespace) -> int:
    from sim.app.progress import LazyProgress
    from config.scenario import load_scenario
    from sim.studies.certify import certify_scenario, format_certificate
    from telemetry.jsonsafe import dumps

    scenario = load_scenario(args.scenario, overrides_of(args.overrides))
    out_dir = args.out_dir or Path("runs") / f"certify-{scenario['scenario']}"
    check_writable(out_dir / "certificate.npz", "--out-dir", create=True)
    progress = None if args.json else LazyProgress(f"certify {scenario['scenario']}")
    try:
        summary = certify_scenario(scenario, out_dir, args.box, args.points, progress)
    finally:
        if progress is not None:
            progress.close()
    emit(dumps(summary) if args.json else format_certificate(summary))
    return EXIT_OK
