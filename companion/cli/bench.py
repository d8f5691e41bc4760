"""``amm bench``: figures, not tests. Every figure is measured next to a
baseline in the same run and reported as a ratio too (the machine is shared
and noisy). Sections from other modules join through ``SECTIONS``."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time

import numpy as np

from companion.settings.config import Config, load_config
from companion.settings.core_config import control_config
from companion.core.control import control_step, reference_step

# (name for --only, module, what it measures): each module has bench_figures(quick: bool) -> dict.
SECTIONS = (
    ("mock", "sitl_mock.bench", "mock autopilot lockstep speed"),
    ("loop", "companion.cli.bench_loop", "loop timing, latency, link budget, flown tracking error"),
    ("tracking", "companion.cli.bench_tracking", "each tracking refinement on each mission (lockstep)"),
    ("light", "companion.cli.bench_light", "amm fly's CPU per cycle and peak RSS, real time against amm sitl"),
)
BLOCK = 50  # calls timed together: perf_counter's own cost stays out of the figure


def _inputs(cfg: Config, n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    lo, hi = np.array(cfg.arm.joint_min), np.array(cfg.arm.joint_max)
    qs = np.hstack([rng.uniform(-5, 5, (n, 3)), rng.uniform(-math.pi, math.pi, (n, 1)),
                    rng.uniform(lo, hi, (n, 3))])
    hd = rng.uniform(-5, 5, (n, 3))
    hdd = rng.uniform(-0.5, 0.5, (n, 3))
    return [(tuple(q), tuple(a), tuple(b)) for q, a, b in zip(qs.tolist(), hd.tolist(), hdd.tolist())]


def _time_blocks(fn, inputs, blocks: int) -> np.ndarray:
    """Per-call microseconds of ``blocks`` blocks of BLOCK calls."""
    out = np.empty(blocks)
    n = len(inputs)
    for b in range(blocks):
        batch = [inputs[(b * BLOCK + i) % n] for i in range(BLOCK)]
        t0 = time.perf_counter_ns()
        for args in batch:
            fn(*args)
        out[b] = (time.perf_counter_ns() - t0) / BLOCK / 1e3
    return out


def controller_figures(cfg: Config, quick: bool = False) -> dict:
    import scipy.linalg                 # the baseline's SVD reference only
    ctrl = control_config(cfg)
    w_inv_sqrt = scipy.linalg.sqrtm(np.array(ctrl.w_inv)).real
    dt = 0.02
    inputs = _inputs(cfg, 2000)

    def fast(q, h_d, hdot_d):
        return control_step(q, h_d, hdot_d, ctrl, dt)

    def baseline(q, h_d, hdot_d):
        return reference_step(q, h_d, hdot_d, ctrl, dt, w_inv_sqrt)

    rounds = 4 if quick else 20
    f_all, b_all = [], []
    for _ in range(rounds):  # interleave, so load changes hit both alike
        f_all.append(_time_blocks(fast, inputs, 20))
        b_all.append(_time_blocks(baseline, inputs, 4))
    f, b = np.concatenate(f_all), np.concatenate(b_all)
    return {
        "controller_step_us": float(np.median(f)),
        "controller_step_p99_us": float(np.percentile(f, 99)),
        "pinv_baseline_step_us": float(np.median(b)),
        "pinv_baseline_step_p99_us": float(np.percentile(b, 99)),
        "controller_speedup_vs_pinv": float(np.median(b) / np.median(f)),
        "controller_calls_timed": int(f.size * BLOCK),
    }


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="amm bench", description="Benchmarks (figures, not pass/fail).")
    p.add_argument("--config", default="default.toml")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (noisier)")
    p.add_argument("--only", choices=["controller"] + [name for name, _m, _w in SECTIONS],
                   help="run one section")
    p.add_argument("--skip", action="append", default=[], choices=["controller"] + [n for n, _m, _w in SECTIONS],
                   help="leave a section out (repeatable)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    cfg = load_config(args.config)
    figures: dict = {}
    if args.only in (None, "controller") and "controller" not in args.skip:
        print("controller step (FK + J + J# + law + limiter) ...", file=sys.stderr)
        figures.update(controller_figures(cfg, args.quick))
    for name, module, what in SECTIONS:
        if args.only not in (None, name) or name in args.skip:
            continue
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as err:
            if err.name != module:
                raise
            continue  # that part of the product is not built yet
        print(f"{what} ...", file=sys.stderr)
        figures.update(mod.bench_figures(args.quick))
    if args.json:
        print(json.dumps(figures))
        return 0
    if "controller_step_us" in figures:
        f = figures
        print(f"controller step     median {f['controller_step_us']:7.2f} us   p99 {f['controller_step_p99_us']:7.2f} us")
        print(f"numpy pinv baseline median {f['pinv_baseline_step_us']:7.2f} us   "
              f"p99 {f['pinv_baseline_step_p99_us']:7.2f} us")
        print(f"speed-up            {f['controller_speedup_vs_pinv']:.1f}x (same run, {f['controller_calls_timed']} calls)")
    if "tracking_refinements" in figures:
        importlib.import_module("companion.cli.bench_tracking").print_table(figures)
    if "cpu_per_cycle_us" in figures:
        f = figures
        print(f"amm fly, short mission  {f['cpu_per_cycle_us']:7.1f} us CPU/cycle "
              f"({f['cpu_fraction_of_core']:.2%} of a core), peak RSS {f['peak_rss_mb']:.1f} MB")
        print(f"reference loop          {f['baseline_cpu_per_cycle_us']:7.1f} us CPU/cycle "
              f"({f['baseline_cpu_fraction_of_core']:.2%}), peak RSS {f['baseline_peak_rss_mb']:.1f} MB; "
              f"ratios {f['cpu_per_cycle_vs_baseline']:.2f}x CPU, {f['peak_rss_vs_baseline']:.2f}x RSS "
              f"(load {f['load_avg_1min']:.2f})")
        print(f"pymavlink floor         {f['floor_cpu_per_cycle_us']:7.1f} us CPU/cycle "
              f"({f['floor_cpu_fraction_of_core']:.2%}; {f['floor_msgs_per_s']:.0f} messages/s parsed, one setpoint "
              f"a cycle); the flight {f['cpu_per_cycle_vs_floor']:.2f}x")
    for key, value in figures.items():
        if not key.startswith(("controller_", "pinv_", "tracking_")):
            print(f"{key:<32} {value:.4g}" if isinstance(value, float) else f"{key:<32} {value}")
    return 0
