"""``amm sweep``: many deterministic lockstep flights on Dask, a table and a summary.

    amm sweep SPEC.toml [--workers N] [--scheduler ADDR] [--out DIR] [--json] [--resume]
              [--format parquet|csv] [--no-plots]
    amm sweep --bench [--bench-flights N]

The spec (:mod:`companion.sweep.spec`) is read and every key and axis value
checked against the configuration declarations before any flight; an error
names the spec file and the key (exit 2). Each flight runs as one Dask task
(:mod:`companion.cli.sweep_run`) on a LocalCluster of ``--workers``
processes (default: one per core) or on the cluster at ``--scheduler``.

Files in ``--out``: ``flights.parquet`` (or ``.csv``, one row per flight,
:mod:`companion.sweep.table`), ``flights.jsonl`` (the journal ``--resume``
reads), ``summary.json`` (what ``--json`` prints) and the plots. Exit code:
0 when every flight flew, 1 when some failed, 2 for a bad spec.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path

from companion.cli import sweep_flight as adapter
from companion.settings.params import ConfigError
from companion.sweep import analysis, table
from companion.sweep.design import flights as design_flights, overrides_for
from companion.sweep.spec import Spec, load_spec


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="amm sweep", description="Fly a sweep of lockstep flights on Dask.")
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="the sweep spec (a path or a shipped name)")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDR", help="a Dask scheduler, e.g. tcp://HOST:8786")
    p.add_argument("--out", default="amm-sweep", metavar="DIR", help="table, summary and plots go here")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--resume", action="store_true", help="skip the flights already in DIR's table")
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet", help="table format")
    p.add_argument("--no-plots", action="store_true", help="skip the plots")
    p.add_argument("--bench", action="store_true", help="flights/min on 1 and 2 local workers, overhead, memory")
    p.add_argument("--bench-flights", type=int, default=12, metavar="N", help="flights per bench run")
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.bench:
        from companion.cli.sweep_bench import bench
        return bench(args.bench_flights, args.json, load_checked)
    if not args.spec:
        print("amm sweep: name a spec (e.g. smoke, or config/sweeps/smoke.toml)", file=sys.stderr)
        return 2
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        print("amm sweep: --workers must be >= 1", file=sys.stderr)
        return 2
    try:
        spec = load_checked(args.spec)
        todo_all = design_flights(spec, lambda m: (adapter.companion_base(m), adapter.mock_base()))
    except ConfigError as err:
        print(f"amm sweep: {err}", file=sys.stderr)
        return 2
    from companion.runtime.outdir import OutDirError, prepare
    try:
        out = prepare(args.out)
    except OutDirError as err:
        print(f"amm sweep: {err}", file=sys.stderr)
        return 2
    return sweep(spec, todo_all, out, args, workers)


def spec_path(name: str) -> str:
    from companion.settings.tomlfile import resolve
    return str(resolve(name, "sweeps"))


def load_checked(name: str) -> Spec:
    """The spec, with every key and every axis value tried on both configurations (ConfigError)."""
    spec = load_spec(spec_path(name), adapter.companion_root(), adapter.mock_root())
    for mission in spec.missions:
        cbase, mbase = adapter.companion_base(mission), adapter.mock_base()
        first = {a.name: a.levels()[0] for a in spec.axes}
        trials = [(None, None, first)]
        for a in spec.axes:
            trials += [(a, v, {**first, a.name: v}) for v in (a.levels() if a.values is not None else [a.lo, a.hi])]
        for axis, value, point in trials:
            comp, mock = overrides_for(spec, point, cbase, mbase)
            try:
                adapter.check_point(mission, comp, mock, spec.sweep.seed)
            except ConfigError as err:
                where = f" (axis {axis.name} = {value!r}" if axis else " (the [set] values"
                raise ConfigError(spec.file, err.key, f"{err.problem}{where}, mission "
                                                      f"{Path(mission).name})") from None
    return spec


def sweep(spec: Spec, todo_all, out: Path, args, workers: int) -> int:
    from companion.cli.sweep_run import (Bar, Journal, dashboard_of, open_client, previous_rows, run_flights,
                                         worker_count, write_table)
    done = previous_rows(out) if args.resume else {}
    keep = {f.id for f in todo_all}
    rows = {fid: r for fid, r in done.items() if fid in keep and analysis.flew(r)}
    todo = [f for f in todo_all if f.id not in rows]
    skipped = len(rows)
    journal = Journal(out / "flights.jsonl", list(rows.values()))
    t0 = time.perf_counter()
    used, flown = 0, []
    try:
        with (open_client(workers, args.scheduler) if todo else contextlib.nullcontext()) as client:
            used = worker_count(client) if todo else 0
            link = dashboard_of(client) if todo else None
            print(f"amm sweep: {len(todo)} flights to fly, {skipped} already in the table, "
                  f"{used} workers" + (f"; dashboard {link}" if link else ""), file=sys.stderr, flush=True)
            bar = Bar(len(todo_all), skipped)

            def on_row(flight, result):
                r = table.row(spec, flight, result)
                rows[flight.id] = r
                flown.append(r)
                journal.append(r)

            try:
                run_flights(client, todo, spec.sweep.timeout_s, on_row, progress=bar)
            finally:
                bar.close()
    finally:
        journal.close()
    wall = time.perf_counter() - t0
    order = {f.id: k for k, f in enumerate(todo_all)}
    ordered = sorted(rows.values(), key=lambda r: order.get(r["flight_id"], math.inf))
    path = write_table(out, ordered, table.columns(spec), args.format)
    summary = summarise(spec, ordered, todo_all, flown, skipped=skipped, workers=used, wall_s=wall)
    summary["table"] = str(path)
    if not args.no_plots:
        from companion.cli.sweep_plots import save_plots
        summary["plots"] = save_plots(spec, ordered, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"amm sweep: {summary['flights']} flown, {summary['failed']} failed, {skipped} skipped in "
          f"{wall:.1f} s ({summary['flights_per_min']:.1f} flights/min); table {path}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary), flush=True)
    return 0 if summary["failed"] == 0 else 1


def summarise(spec: Spec, rows: list[dict], flights, flown: list[dict], *, skipped: int, workers: int,
              wall_s: float) -> dict:
    """The summary object (``--json`` and ``summary.json``); ``flown`` are this run's rows.

    ``failed`` counts this run's flights that did not fly, complete and land;
    ``errors`` those that did not fly at all (exception, timeout, lost worker).
    """
    obj = spec.sweep.objective
    axes = [a.name for a in spec.axes]
    by_id = {f.id: f for f in flights}
    pts = analysis.by_point(rows, axes, obj)
    return _clean({
        "spec": spec.file, "flights": len(flown), "skipped": skipped,
        "failed": sum(not analysis.sound(r) for r in flown), "errors": sum(not analysis.flew(r) for r in flown),
        "total": len(rows), "workers": workers, "wall_s": wall_s,
        "flights_per_min": 60.0 * len(flown) / wall_s if wall_s > 0 else 0.0,
        "compute_s": sum(r.get("wall_s") or 0.0 for r in flown),
        "objective": obj, "best": analysis.best(pts, obj), "pareto": analysis.pareto(pts, obj),
        "sensitivity": {m: analysis.sensitivity([r for r in rows if r["mission"] == m], axes, obj,
                                                spec.sweep.design == "grid")
                        for m in sorted({r["mission"] for r in rows})},
        "worst": [{**{k: r.get(k) for k in ("flight_id", "mission", "seed", obj, "completed", "landed",
                                             "failsafes", "error") if k in r},
                   "params": {a: r.get(a) for a in axes},
                   "command": table.reproduce(by_id[r["flight_id"]]) if r["flight_id"] in by_id else None}
                  for r in analysis.worst(rows, obj, spec.sweep.worst)],
    })


def _clean(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj
