"""``amm serve``: the systemd service (Type=notify).

    amm serve --config FILE [--connect URL] [--speedup X] [--out DIR] [--view [HOST:]PORT]

Connects and heartbeats; sends ``READY=1`` once the vehicle is connected
and healthy; then waits, sending nothing, until the pilot or the ground
station switches the armed vehicle *to* GUIDED/OFFBOARD. It then flies the
configured trajectory from wherever the end effector is (the trajectory is
shifted to start there), holds at its end, and yields the moment the mode
changes away (no further setpoint after that heartbeat). ``WATCHDOG=1`` is
sent only after a completed cycle, so a hung loop is restarted by systemd.
SIGTERM: ``STOPPING=1``, one zero-velocity setpoint if we were in control
(the autopilot holds), the autopilot parameters we changed written back,
clean exit. A vehicle already in GUIDED/OFFBOARD when the service becomes
ready is not taken over (the log says so): the hand-over is the switch.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from companion.runtime import app, servobus
from companion.settings.config import load_config
from companion.runtime.flightlog import CycleCsv, TlogWriter
from companion.mavlink.link import Link, LinkConfigError
from companion.flight.mission import SERVICE, Phase
from companion.runtime.notify import Notifier
from companion.settings.params import ConfigError
from companion.runtime.loop import FlightLoop
from companion.runtime.paramkeep import ParamKeeper
from companion.cli.fly import PARAM_STATE
from companion.view import attach as view_hooks


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="amm serve", description="The companion service (systemd Type=notify).")
    p.add_argument("--config", required=True, metavar="FILE", help="configuration / mission TOML")
    p.add_argument("--connect", metavar="URL", help="override link.url")
    p.add_argument("--speedup", type=float, default=1.0, help="clock speed-up (tests against a fast mock)")
    p.add_argument("--out", metavar="DIR",
                   help="write DIR/<UTC start time>/flight.tlog and cycles.csv")
    p.add_argument("--signing-key", metavar="FILE",
                   help="sign with this 32-byte key file (mode 600); same as [signing] enabled + key_file")
    view_hooks.add_arguments(p)                 # --view [HOST:]PORT (the live view)
    return p


class Watchdog:
    """WATCHDOG=1 after successful cycles, at most every ``interval_s`` of wall time."""

    def __init__(self, notifier: Notifier, interval_s: float, speedup: float) -> None:
        self.notifier = notifier
        self.interval = interval_s * speedup
        self.last = -1e18
        self.ready = False

    def __call__(self, runner, _sched) -> None:
        now = runner.clock.now()
        if not self.ready and runner.phase in (Phase.IDLE, Phase.TRACK, Phase.HOLD):
            self.ready = True
            self.notifier.ready("connected, vehicle healthy, waiting for GUIDED/OFFBOARD")
            p, mode = runner.profile, runner.flight.vehicle.mode()
            if p is not None and mode is not None and p.is_control_mode(mode):
                app.stderr_note(now, f"ready, but the vehicle is already in {p.control_mode_name}: not taking "
                                     f"over (the hand-over is a switch to {p.control_mode_name}); switch to "
                                     f"another mode and back to hand over")
        if now - self.last >= self.interval:
            self.last = now
            self.notifier.watchdog()


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        overrides = {"link": {"url": args.connect}} if args.connect else {}
        overrides.update(app.signing_overrides(args.signing_key))
        overrides.update(view_hooks.overrides(args))
        cfg = load_config(args.config, overrides or None)
        core = app.make_core(cfg)
        # amm check, before anything: shifted to where it is handed over, no take-off of ours
        app.check_feasible(cfg, core, app.track_duration(cfg, core), shifted=True, service=True)
        endpoint = app.endpoint_of(cfg, bool(args.connect))
        if not args.speedup > 0:
            raise LinkConfigError("--speedup must be > 0")
        signing = app.open_signing(cfg)
    except (ConfigError, LinkConfigError, view_hooks.ViewAddressError) as err:
        print(f"amm serve: {err}", file=sys.stderr)
        return 2
    cfg = app.fit_arm_rate(cfg, endpoint)
    verdict = app.check_budget(cfg, endpoint)
    app.stderr_note(0.0, f"link budget: {verdict.message}; arm commands up to "
                         f"{cfg.servos.max_rate_hz:.3g} Hz per joint")
    if verdict.level == "refuse":
        print(f"amm serve: refusing to start: {verdict.message}", file=sys.stderr)
        return 2
    try:
        bus = servobus.make_bus(cfg)            # a direct servos.bus, or None
        if bus is not None:
            bus.open()
    except ConfigError as err:
        print(f"amm serve: {err}", file=sys.stderr)
        return 2
    except servobus.ServoBusError as err:
        print(f"amm serve: servos.bus = {cfg.servos.bus!r}: {err}", file=sys.stderr)
        return 2
    try:
        return serve(cfg, core, endpoint, args, signing, bus)
    finally:
        if bus is not None:
            bus.close()             # every exit path: the servos keep their last targets


def state_dir(args) -> Path | None:
    """Where the operator's parameter values wait to be restored: systemd's
    ``StateDirectory`` ($STATE_DIRECTORY), else ``--out``, else nowhere."""
    if os.environ.get("STATE_DIRECTORY"):
        return Path(os.environ["STATE_DIRECTORY"].split(":")[0])
    return Path(args.out) if args.out else None


def serve(cfg, core, endpoint, args, signing=None, bus=None) -> int:
    clock = app.make_clock(args.speedup)
    try:
        view = view_hooks.open_view(cfg, app.stderr_note)     # the live view, on its own thread
    except (OSError, view_hooks.ViewAddressError) as err:
        print(f"amm serve: --view: {err}", file=sys.stderr)
        return 2
    notifier = Notifier()
    tlog = csv = None
    if args.out:
        # One folder per run: a restart by systemd must not overwrite the last flight's logs.
        out = Path(args.out) / time.strftime("%Y%m%d-%H%M%S", time.gmtime())
        out.mkdir(parents=True, exist_ok=True)
        tlog, csv = TlogWriter(out / "flight.tlog"), CycleCsv(out / "cycles.csv")
    link = app.watch_conflicts(cfg, Link(endpoint, clock, source_component=cfg.link.source_component,
                                         reconnect_interval_s=cfg.link.reconnect_interval_s, tlog=tlog,
                                         signing=signing))
    runner = FlightLoop(cfg, core, link, clock, table=SERVICE, logs=view.sink(csv), on_note=app.stderr_note,
                        keeper=ParamKeeper(state_dir(args) / PARAM_STATE if state_dir(args) else None), bus=bus)
    app.report_conflicts_to(runner)
    interval = notifier.watchdog_interval_s() or 1.0
    old = app.install_signals(runner, ("SIGTERM", "SIGINT"))
    try:
        link.open()
        app.run(runner, clock, cfg.rate.control_hz, float("inf"), view.hook(Watchdog(notifier, interval, args.speedup)))
        notifier.stopping(f"stopping: {runner.stop_reason}")
    except KeyboardInterrupt:
        notifier.stopping("stopping now")
    finally:
        app.restore_signals(old)
        runner.restore_params(app.wall_wait)
        link.close()
        for f in (tlog, csv):
            if f is not None:
                f.close()
        notifier.close()
        view.close()
    app.stderr_note(clock.now(), f"rejected input: {app.rejections(runner)}; "
                                 f"conflicts: {len(app.conflicts(runner))}")
    app.stderr_note(clock.now(), f"stopped ({runner.stop_reason})")
    return 0
