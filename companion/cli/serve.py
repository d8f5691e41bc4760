"""``amm serve``: the systemd service (Type=notify).

    amm serve --config FILE [--connect URL] [--speedup X] [--out DIR] [--view [HOST:]PORT]

Connects and heartbeats; sends ``READY=1`` once the vehicle is connected
and healthy; then waits, sending nothing, until the pilot or the ground
station switches the armed vehicle *to* GUIDED/OFFBOARD. It then flies the
configured trajectory from wherever the end effector is (the trajectory is
shifted to start there), holds at its end, and yields the moment the mode
changes away (no further setpoint after that heartbeat). ``WATCHDOG=1`` is
sent only after a completed cycle and only while the service is ready
(:class:`Watchdog`), so a hung loop is restarted by systemd. An autopilot
lost, rebooted or whose telemetry stopped sends the service back to its
setup (streams, parameters); one that cannot get ready again exits 1.
``--out DIR`` keeps a bounded history of run folders (``[logs]``).
SIGTERM: ``STOPPING=1``, one zero-velocity setpoint if we were in control
(the autopilot holds), the autopilot parameters we changed written back,
clean exit. A vehicle already in GUIDED/OFFBOARD when the service becomes
ready is not taken over (the log says so): the hand-over is the switch.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from companion.runtime import app, outdir, servobus
from companion.settings.config import load_config
from companion.runtime.flightlog import CycleCsv, TlogWriter
from companion.runtime.history import IdleDecimation, LogRotation, RunHistory
from companion.mavlink.link import LinkConfigError, check_listen
from companion.flight.mission import SERVICE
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
    """systemd's READY=1 and WATCHDOG=1 only while the service can act (``FlightCore.ready``:
    set up, the autopilot heard, idle or flying a hand-over), WATCHDOG=1 after completed
    cycles at most every ``interval_s`` of wall time (a hung loop is restarted).

    Readiness lost (the autopilot lost, rebooted, its telemetry stopped) stops the pets and
    tells systemd (``STATUS=``) why; while the setup is redone the watchdog's timeout is
    raised to ``recover_s`` (``WATCHDOG_USEC=``, which also restarts its timer), the
    longest the service takes to be ready again or give up (exit 1). Ready again: READY=1
    and the unit's own timeout back."""

    def __init__(self, notifier: Notifier, interval_s: float, speedup: float, recover_s: float = 0.0) -> None:
        self.notifier = notifier
        self.interval = interval_s * speedup
        self.last = -1e18
        self.ready = False
        self.readied = 0                     # times READY=1 was sent
        self.unit_usec = os.environ.get("WATCHDOG_USEC", "") if notifier.enabled else ""
        self.recover_usec = int((recover_s / speedup + 30.0) * 1e6)

    def __call__(self, runner, _sched) -> None:
        now = runner.clock.now()
        ready = runner.flight.ready
        if ready and not self.ready:
            self.ready, self.last = True, -1e18
            again = self.readied > 0
            self.readied += 1
            extra = [f"WATCHDOG_USEC={self.unit_usec}"] if again and self.unit_usec else []
            self.notifier.notify("READY=1", "STATUS=connected, vehicle healthy, waiting for GUIDED/OFFBOARD",
                                 *extra)
            if again:
                runner.note("ready again: waiting for the pilot's hand-over")
            p, mode = runner.profile, runner.flight.vehicle.mode()
            if p is not None and mode is not None and p.is_control_mode(mode):
                app.stderr_note(now, f"ready, but the vehicle is already in {p.control_mode_name}: not taking "
                                     f"over (the hand-over is a switch to {p.control_mode_name}); switch to "
                                     f"another mode and back to hand over")
        elif not ready and self.ready:
            self.ready = False
            extra = [f"WATCHDOG_USEC={self.recover_usec}"] if self.unit_usec else []
            self.notifier.notify(f"STATUS=not ready ({runner.phase.value}): the autopilot was lost, rebooted or "
                                 f"its telemetry stopped; redoing the setup", *extra)
        if ready and now - self.last >= self.interval:
            self.last = now
            self.notifier.watchdog()


def exit_code(runner) -> int:
    """0 when stopped by a signal; 1 when the service gave up (it could not get ready
    again: systemd's Restart=on-failure starts it afresh)."""
    return 1 if runner.finished and not runner.stop_reason else 0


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
        check_listen(endpoint)                  # a udpin/tcpin port another program holds: refused now
        if app.speedup_problem(args.speedup):
            raise LinkConfigError(app.speedup_problem(args.speedup))
        signing = app.open_signing(cfg)
        if args.out:
            outdir.prepare(args.out)            # the log history's folder, before anything is sent
    except (ConfigError, LinkConfigError, view_hooks.ViewAddressError, outdir.OutDirError) as err:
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
    from companion.runtime.memlock import lock_memory
    app.stderr_note(0.0, lock_memory())         # the unit's LimitMEMLOCK=infinity: out of swap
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
    raw = app.open_link(cfg, endpoint, clock, signing, "amm serve")
    if raw is None:
        return 2
    try:
        view = view_hooks.open_view(cfg, app.stderr_note)     # the live view, on its own thread
    except (OSError, view_hooks.ViewAddressError) as err:
        raw.close()
        print(f"amm serve: --view: {err}", file=sys.stderr)
        return 2
    notifier = Notifier()
    tlog = csv = history = None
    if args.out:
        # One folder per run (a restart by systemd must not overwrite the last flight's logs),
        # a bounded history of them ([logs]; companion/runtime/history.py).
        lc = cfg.logs
        history = RunHistory(args.out, lc.keep_runs, lc.max_total_mb)
        out = history.new_run()
        if history.removed:
            app.stderr_note(0.0, f"log history ({lc.keep_runs} runs, {lc.max_total_mb:g} MB): removed "
                                 f"{len(history.removed)} old run folder(s), the oldest {history.removed[0]}")
            history.removed.clear()
        tlog, csv = TlogWriter(out / "flight.tlog"), CycleCsv(out / "cycles.csv")
        raw.tlog = tlog
    link = app.watch_conflicts(cfg, raw)
    rows = IdleDecimation(csv, cfg.logs.idle_row_s) if csv is not None and cfg.logs.idle_row_s > 0 else csv
    runner = FlightLoop(cfg, core, link, clock, table=SERVICE, logs=view.sink(rows), on_note=app.stderr_note,
                        keeper=ParamKeeper(state_dir(args) / PARAM_STATE if state_dir(args) else None), bus=bus)
    app.report_conflicts_to(runner)
    interval = notifier.watchdog_interval_s() or 1.0
    old = app.install_signals(runner, ("SIGTERM", "SIGINT"))
    try:
        fs = cfg.failsafe
        watchdog = Watchdog(notifier, interval, args.speedup, 2 * fs.healthy_timeout_s + fs.heartbeat_timeout_s)
        hook = view.hook(watchdog)
        if history is not None:
            hook = LogRotation(history, tlog, csv, cfg.logs.max_run_mb, then=hook)
        app.run(runner, clock, cfg.rate.control_hz, float("inf"), hook)
        notifier.stopping(f"stopping: {runner.stop_reason or 'gave up: not ready again'}")
    except KeyboardInterrupt:
        notifier.stopping("stopping now")
    finally:
        runner.flush_notes()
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
    code = exit_code(runner)
    app.stderr_note(clock.now(), f"stopped ({runner.stop_reason})" if not code else
                    "stopped: gave up, not ready again (exit 1: systemd restarts the service)")
    return code
