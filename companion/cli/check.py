"""``amm check MISSION [--json]``: can this mission be flown? (:mod:`companion.flight.feasibility`)

Samples the mission's trajectory over its tracking time and flies the law
on it step by step under perfect velocity tracking, as ``amm fly`` would
fly it: peak speed, acceleration, yaw and joint rates against the limits,
the arm's joints along the path, the error, the fence, the take-off and the
go-to-start. Prints one table (``--json``: one JSON object instead).
Exit code 0 when feasible; 2 when not, with one line on stderr naming the
file, the first limit broken, where and the value (or a bad file or option).
``amm fly`` and ``amm serve`` run the same check before anything is sent.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from companion.flight import feasibility
from companion.runtime import app
from companion.settings.config import load_config


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="amm check", description="Check that a mission can be flown.")
    p.add_argument("mission", metavar="MISSION", help="mission TOML, a path or a shipped name (e.g. saddle)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout instead of the table")
    return p


def mission_path(name: str) -> str:
    """As ``amm fly --mission``: a path, else a shipped mission's name."""
    return f"missions/{name}" if "/" not in name and not Path(name).exists() else name


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    cfg = load_config(mission_path(args.mission))       # ConfigError: one line, exit 2 (companion.cli)
    core = app.make_core(cfg)
    duration = app.track_duration(cfg, core)
    verdict = feasibility.check(cfg, core, duration, cfg.mission.shift_to_start)
    if args.json:
        print(json.dumps(_clean(verdict.as_dict() | {"mission": cfg.source})), flush=True)
    else:
        print(f"{cfg.source}: {cfg.trajectory.name} trajectory, {duration:g} s of tracking at "
              f"{cfg.rate.control_hz:g} Hz, under perfect velocity tracking")
        print(feasibility.table(verdict), flush=True)
    if not verdict.feasible:
        print(f"amm check: {cfg.source}: {verdict.first.key}: infeasible: {verdict.problem}", file=sys.stderr)
        return 2
    return 0


def _clean(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj
