"""``amm fly``: the mission runner.

    amm fly [--connect URL] [--sim [--lockstep]] [--profile ardupilot|px4] [--mission FILE|NAME]
            [--speedup X] [--out DIR] [--json] [--plots auto|yes|no] [--view [HOST:]PORT]
            [--set KEY=VALUE ...] [--mock-set KEY=VALUE ...] [--seed N]

Connects, waits for a healthy vehicle, sets GUIDED/OFFBOARD, arms, takes
off, goes to the trajectory's start, tracks it, holds, lands. ``--sim``
starts the mock autopilot on loopback UDP and flies against it (so
``amm fly --sim`` flies the paper's saddle). ``--sim --lockstep`` flies the
mock in this process on a manual clock, as fast as the machine allows and the
same numbers on every run (:mod:`companion.cli.sweep_flight`); ``--mock-set``
and ``--seed`` set its mock (the seed feeds its wind, noise and link faults),
so a sweep's flight is reproduced exactly. ``--set`` sets any declared
companion parameter over the mission's. The plots (Fig. 6 and 7 as PNG)
are drawn after the landing; ``--plots auto`` (the default) draws them
against the built-in mock (``--sim``) and not against an autopilot, where
this runs on the companion computer: matplotlib costs there nearly as much
CPU as the whole flight and more than doubles the peak memory (docs/results.md,
Running light). Progress goes to stderr; with
``--json`` stdout carries exactly one JSON object. Exit code: 0 when the
mission completed and the vehicle landed, 1 otherwise, 2 for bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

from companion.runtime import app, outdir, servobus
from companion.settings.config import load_config
from companion.runtime.flightlog import CycleCsv, TlogWriter
from companion.mavlink.link import LinkConfigError, check_listen, parse_url
from companion.runtime.notify import Notifier
from companion.settings.params import ConfigError
from companion.runtime.loop import FlightLoop
from companion.runtime.paramkeep import ParamKeeper
from companion.view import attach as view_hooks


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="amm fly", description="Fly a mission against an autopilot.")
    p.add_argument("--connect", metavar="URL",
                   help="pymavlink connection string (default: the mission's link.url)")
    p.add_argument("--sim", action="store_true", help="start the mock autopilot on loopback and fly it")
    p.add_argument("--profile", choices=("ardupilot", "px4"), help="autopilot profile (default: auto)")
    p.add_argument("--mission", default="saddle", metavar="FILE|NAME",
                   help="mission TOML, a path or a shipped name (default: saddle)")
    p.add_argument("--speedup", type=float, default=1.0, metavar="X",
                   help="run the clock X times faster (the autopilot must run at X too)")
    p.add_argument("--out", default="amm-flight", metavar="DIR", help="logs and plots go here")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.add_argument("--plots", choices=("auto", "yes", "no"), default="auto",
                   help="save fig6/fig7 PNGs after the landing (auto: with --sim only; "
                        "matplotlib more than doubles the flight's peak memory)")
    p.add_argument("--baud", type=int, help="serial baud rate (default: link.baud)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="sign with this 32-byte key file (mode 600); same as [signing] enabled + key_file")
    view_hooks.add_arguments(p)                 # --view [HOST:]PORT (the live view)
    p.add_argument("--lockstep", action="store_true",
                   help="with --sim: mock and companion in one process on a manual clock (deterministic)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                   help="set a declared parameter, e.g. gains.t_lead_s=0.3 or gains.K=[2,2,2] (repeatable)")
    p.add_argument("--mock-set", action="append", default=[], metavar="KEY=VALUE", dest="mock_sets",
                   help="with --lockstep: set a mock parameter, e.g. faults.loss=0.1 (repeatable)")
    p.add_argument("--seed", type=int, metavar="N",
                   help="with --lockstep: seed of the mock's wind, noise and link faults")
    return p


def parse(argv):
    try:
        args = parser().parse_args(argv)
    except SystemExit as exc:
        return None, int(exc.code or 0)
    if app.speedup_problem(args.speedup):
        print(f"amm fly: {app.speedup_problem(args.speedup)}", file=sys.stderr)
        return None, 2
    if args.sim and args.connect:
        print("amm fly: --sim and --connect exclude each other", file=sys.stderr)
        return None, 2
    if args.lockstep and not args.sim:
        print("amm fly: --lockstep needs --sim (it flies the built-in mock)", file=sys.stderr)
        return None, 2
    if args.lockstep and args.view:
        print("amm fly: --lockstep --view: a lockstep flight runs faster than real time, so there is nothing "
              "to watch live; fly it, then replay it with amm view DIR", file=sys.stderr)
        return None, 2
    if args.lockstep and (args.speedup != 1.0 or args.signing_key or args.baud):
        print("amm fly: --lockstep runs as fast as it can, unsigned, without a serial link: "
              "no --speedup, --signing-key or --baud", file=sys.stderr)
        return None, 2
    if (args.mock_sets or args.seed is not None) and not args.lockstep:
        print("amm fly: --mock-set and --seed need --sim --lockstep", file=sys.stderr)
        return None, 2
    if args.seed is not None and args.seed < 0:
        print("amm fly: --seed must be >= 0", file=sys.stderr)
        return None, 2
    return args, None


def load(args):
    overrides = {}
    if args.profile:
        overrides["profile"] = {"autopilot": args.profile}
    if args.connect:
        overrides["link"] = {"url": args.connect}
    if args.baud:
        overrides.setdefault("link", {})["baud"] = args.baud
    overrides.update(app.signing_overrides(args.signing_key))
    overrides.update(view_hooks.overrides(args))
    path = f"missions/{args.mission}" if "/" not in args.mission \
        and not Path(args.mission).exists() else args.mission
    if args.sets:
        from companion.cli.sweep_flight import companion_assignments
        overrides = companion_assignments(load_config(path, overrides or None), args.sets, overrides)
    return load_config(path, overrides or None)


def main(argv: list[str] | None = None) -> int:
    args, code = parse(sys.argv[1:] if argv is None else argv)
    if args is None:
        return code
    try:
        cfg = load(args)
        core = app.make_core(cfg)
        duration = app.track_duration(cfg, core)
        app.check_feasible(cfg, core, duration, cfg.mission.shift_to_start)   # amm check, before anything
        endpoint = app.endpoint_of(cfg, bool(args.connect)) if not args.sim else None
        if endpoint is not None:
            check_listen(endpoint)              # a udpin/tcpin port another program holds: refused now
        signing = app.open_signing(cfg)
        mock = None
        if args.lockstep:
            from companion.cli import sweep_flight
            mock = sweep_flight.mock_config(args.mock_sets, args.seed, cfg, source="--mock-set")
        outdir.prepare(args.out)                # the logs' folder: usable, before anything is sent
        bus = servobus.make_bus(cfg)            # a direct servos.bus, or None
    except (ConfigError, LinkConfigError, view_hooks.ViewAddressError, outdir.OutDirError) as err:
        print(f"amm fly: {err}", file=sys.stderr)
        return 2
    try:
        if bus is not None:
            bus.open()
    except servobus.ServoBusError as err:
        print(f"amm fly: servos.bus = {cfg.servos.bus!r}: {err}", file=sys.stderr)
        return 2
    try:
        return start(cfg, core, args, duration, endpoint, signing, mock, bus)
    finally:
        if bus is not None:
            bus.close()             # every exit path: the servos keep their last targets


def start(cfg, core, args, duration: float, endpoint, signing, mock, bus) -> int:
    """After the configuration and the servo bus: the lockstep flight, or the sim's or the link's."""
    if args.lockstep:
        return fly_lockstep(cfg, mock, args, duration, bus)
    sim = None
    try:
        if args.sim:
            from companion.cli.simlaunch import start_sim
            flavour = cfg.profile.autopilot if cfg.profile.autopilot != "auto" else "ardupilot"
            sim = start_sim(profile=flavour, speedup=args.speedup,
                            signing_key=cfg.signing.key_file if signing else None)
            endpoint = parse_url(sim.url)
        cfg = app.fit_arm_rate(cfg, endpoint)
        verdict = app.check_budget(cfg, endpoint)
        app.stderr_note(0.0, f"link budget: {verdict.message}; arm commands up to "
                             f"{cfg.servos.max_rate_hz:.3g} Hz per joint")
        if verdict.level == "refuse":
            print(f"amm fly: refusing to start: {verdict.message}", file=sys.stderr)
            return 2
        return fly(cfg, core, endpoint, args, duration, signing, bus)
    finally:
        if sim is not None:
            sim.stop()


#: The operator's values of the autopilot parameters we change, until restored (next to the logs).
PARAM_STATE = "autopilot_params.json"


def fly(cfg, core, endpoint, args, duration: float, signing=None, bus=None) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    clock = app.make_clock(args.speedup)
    raw = app.open_link(cfg, endpoint, clock, signing, "amm fly")
    if raw is None:
        return 2
    try:
        view = view_hooks.open_view(cfg, app.stderr_note)     # the live view, on its own thread
    except (OSError, view_hooks.ViewAddressError) as err:
        raw.close()
        print(f"amm fly: --view: {err}", file=sys.stderr)
        return 2
    tlog = raw.tlog = TlogWriter(out / "flight.tlog")
    csv = CycleCsv(out / "cycles.csv")
    link = app.watch_conflicts(cfg, raw)
    runner = FlightLoop(cfg, core, link, clock, logs=view.sink(csv), on_note=app.stderr_note,
                        keeper=ParamKeeper(out / PARAM_STATE), bus=bus)
    app.report_conflicts_to(runner)
    progress = view.hook(Progress(cfg.rate.status_print_hz))
    old = app.install_signals(runner)
    until = clock.now() + app.time_bound(cfg, duration)
    sched = None
    notifier = Notifier()                   # a no-op unless started by systemd
    try:
        sched = app.run(runner, clock, cfg.rate.control_hz, until, progress)
        if runner.stop_reason == "SIGTERM":
            # Stopped at once (zero velocity sent; the autopilot holds): exit
            # within a cycle or two, so no plots.
            notifier.stopping("stopping: SIGTERM, vehicle left holding")
    except KeyboardInterrupt:
        app.stderr_note(clock.now(), "interrupted twice: stopping now")
    finally:
        runner.flush_notes()
        notifier.close()
        app.restore_signals(old)
        runner.restore_params(app.wall_wait)   # every exit path: the operator's parameter values
        link.close()
        tlog.close()
        csv.close()
        view.close()
    return report(cfg, runner, out, args, clock, sched, view.url)


def fly_lockstep(cfg, mock, args, duration: float, bus=None) -> int:
    """``--sim --lockstep``: the mock in this process, a manual clock; same logs, plots and report."""
    from companion.cli import sweep_flight
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.view.enabled:
        app.stderr_note(0.0, f"{cfg.source}: view.enabled is ignored: a lockstep flight runs faster than "
                             f"real time; replay it with amm view {out}")
    tlog = TlogWriter(out / "flight.tlog")
    csv = CycleCsv(out / "cycles.csv")
    try:
        runner = sweep_flight.fly(cfg, mock, until_s=app.time_bound(cfg, duration), logs=csv, tlog=tlog,
                                  on_note=app.stderr_note, bus=bus)
    finally:
        tlog.close()
        csv.close()
    return report(cfg, runner, out, args, runner.clock, None)


def report(cfg, runner, out: Path, args, clock, sched, view_url: str | None = None) -> int:
    """The flight's summary (JSON with ``--json``), plots and exit code, for either kind of flight."""
    summary = runner.summary()
    summary["overruns"] = sched.overruns if sched else 0
    guard = getattr(sched, "guard", None)
    summary["overload"] = guard.report() if guard is not None else None   # missed deadlines, episodes
    stats = sched.stats() if sched else None
    summary["period_error_p99_ms"] = stats.error_p99_s * 1e3 if stats and stats.cycles else None
    summary["settle_s"] = cfg.mission.settle_s
    summary["profile"] = runner.profile.name if runner.profile else None
    summary["rejected"] = app.rejections(runner)
    summary["conflicts"] = app.conflicts(runner)
    summary["servo_bus"] = runner.bus.report() if runner.bus is not None else None
    summary["out"] = str(out)
    summary["view_url"] = view_url
    plots = save_plots(cfg, runner, out) if wants_plots(args) and runner.stop_reason != "SIGTERM" else []
    summary["files"] = plots + [str(out / "flight.tlog"), str(out / "cycles.csv")]
    ok = summary["completed"] and summary["landed"]
    app.stderr_note(clock.now(), f"{'mission completed, landed' if ok else 'mission NOT completed'}; "
                    f"rms error {fmt_cm(summary['rms_error_m'])}, max {fmt_cm(summary['max_error_m'])}")
    if args.json:
        print(json.dumps(clean(summary)), flush=True)
    return 0 if ok else 1


class Progress:
    """Live progress (phase, time, error) on stderr at a few lines per second."""

    def __init__(self, hz: float) -> None:
        self.period = 1.0 / hz
        self.last = -math.inf

    def __call__(self, runner, sched) -> None:
        now = runner.clock.now()
        if now - self.last < self.period * runner.clock_speedup_hint():
            return
        self.last = now
        err = runner.tally.final_error_m if runner.phase.value == "track" else math.nan
        line = f"{runner.phase.value:<12} t={now:7.1f} s"
        if math.isfinite(err):
            line += f"  |e|={err * 100:6.2f} cm"
        print(line, file=sys.stderr, flush=True)


def wants_plots(args) -> bool:
    """``--plots``: yes, no, or auto (yes against the built-in mock, no against an autopilot)."""
    choice = getattr(args, "plots", "auto")
    return choice == "yes" or (choice == "auto" and bool(getattr(args, "sim", False)))


def save_plots(cfg, runner, out: Path) -> list[str]:
    samples = list(runner.tally.track)
    if len(samples) < 2:
        return []
    from companion.runtime import plots
    t = [s[0] for s in samples]
    files = [plots.save_path_plot(out / "fig6_path.png", t, [s[1] for s in samples],
                                  [s[2] for s in samples], [s[3] for s in samples], cfg.arm.geometry,
                                  title="End-effector path, flown (Fig. 6)"),
             plots.save_error_plot(out / "fig7_error.png", t, [s[4] for s in samples],
                                   title="Position error, flown (Fig. 7)")]
    return [str(f) for f in files]


def fmt_cm(x) -> str:
    return "n/a" if x is None else f"{x * 100:.2f} cm"


def clean(obj):
    """JSON-safe: NaN/inf become null, dataclasses dicts."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if dataclasses.is_dataclass(obj):
        return clean(dataclasses.asdict(obj))
    return obj
