"""``amm simulate``: the offline closed loop, its CSV, plots and figures."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from companion.settings.config import BUILTIN_TRAJECTORIES, load_config
from companion.settings.core_config import control_config
from companion.runtime.outdir import OutDirError, prepare
from companion.runtime.plots import save_error_plot, save_path_plot
from companion.runtime.progress import Progress
from companion.core.simulate import SimResult, simulate, summarize
from companion.core.trajectories import make_trajectory

CSV_COLUMNS = (["t"] + [f"hd_{a}" for a in "xyz"] + [f"h_{a}" for a in "xyz"] + [f"e_{a}" for a in "xyz"]
               + ["v_ul", "v_um", "v_un", "v_omega", "v_dq1", "v_dq2", "v_dq3", "saturated", "joint_cut"]
               + ["q_x", "q_y", "q_z", "q_psi", "q_1", "q_2", "q_3"])


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="amm simulate", description=(
        "Closed loop of the kinematic controller under perfect velocity tracking "
        "(the paper's assumption). Writes a CSV of every step and the Fig. 6 / Fig. 7 plots."))
    p.add_argument("--config", default="default.toml", help="TOML file or shipped name (default: default.toml)")
    p.add_argument("--trajectory", choices=BUILTIN_TRAJECTORIES,
                   help="override the config's trajectory (csv and python: name them in the config)")
    p.add_argument("--duration", type=float, help="simulated seconds (default: config simulation.duration_s)")
    p.add_argument("--settle", type=float, help="error figures over t >= settle (default: config, 20 s)")
    p.add_argument("--out", default="runs/simulate", help="output folder (default: runs/simulate)")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    return p


def write_csv(path: Path, res: SimResult) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for i in range(res.t.size):
            w.writerow([f"{res.t[i]:.4f}", *(f"{x:.9g}" for x in res.h_d[i]), *(f"{x:.9g}" for x in res.h[i]),
                        *(f"{x:.6e}" for x in res.e[i]), *(f"{x:.9g}" for x in res.v[i]),
                        int(res.saturated[i]), int(res.joint_cut[i]), *(f"{x:.9g}" for x in res.q[i])])


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    cfg = load_config(args.config)
    duration = cfg.simulation.duration_s if args.duration is None else args.duration
    settle = cfg.simulation.settle_s if args.settle is None else args.settle
    if not duration > 0 or duration > 86400:
        p.error(f"--duration must be in (0, 86400] s, got {duration}")
    if settle < 0:
        p.error(f"--settle must be >= 0 s, got {settle}")
    traj = make_trajectory(cfg.trajectory, args.trajectory)
    name = args.trajectory or cfg.trajectory.name
    try:
        out = prepare(args.out)                 # before the integration: fail in a line, not after it
    except OutDirError as err:
        print(f"amm simulate: {err}", file=sys.stderr)
        return 2

    progress = Progress(f"simulate {name}", duration)
    res = simulate(control_config(cfg), cfg.simulation, traj, duration, on_progress=progress.update)
    progress.done()
    if res.t.size > 50_000:
        print(f"simulate {name}: writing {res.t.size} rows and the plots ...", file=sys.stderr)
    figures = summarize(res, settle, cfg.simulation.lyapunov_tol, cfg.gains.L)
    figures.update(trajectory=name, config=cfg.source)

    write_csv(out / "simulation.csv", res)
    save_path_plot(out / "fig6_path.png", res.t, res.h_d, res.h, res.q, cfg.arm.geometry,
                   title=f"{name}: end-effector path, vehicle and arm (Fig. 6)")
    save_error_plot(out / "fig7_error.png", res.t, res.e, title=f"{name}: position error (Fig. 7)")
    figures["outputs"] = sorted(str(f) for f in out.iterdir())
    (out / "summary.json").write_text(json.dumps(figures, indent=2) + "\n")

    if args.json:
        print(json.dumps(figures))
    else:
        print(f"{name}: {figures['steps']} steps over {duration:g} s (config {cfg.source})")
        print(f"  initial error  {figures['initial_error_m'] * 1e3:.4g} mm")
        print(f"  final error    {figures['final_error_m'] * 1e3:.3g} mm")
        print(f"  after {settle:g} s: rms {figures['rms_error_m'] * 1e3:.3g} mm, "
              f"max {figures['max_error_m'] * 1e3:.3g} mm")
        print(f"  V = e'e/2 increased at {figures['lyapunov_increases']} steps (tolerance "
              f"{figures['lyapunov_tol_m2']:g} m^2); saturated {figures['saturated_fraction'] * 100:.1f}% "
              f"of steps; corrective term peaked at {figures['max_corr_over_L'] * 100:.0f}% of L")
        print(f"  wrote {out}/simulation.csv, fig6_path.png, fig7_error.png, summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
