"""What ``amm fly`` and ``amm serve`` share: wiring the core, the clock, the loop.

This is the edge of the program: it builds the objects (one clock for the
process, the link, the logs) and drives :class:`companion.runtime.loop.FlightLoop`
at a fixed rate. Nothing here decides anything about the flight.
"""

from __future__ import annotations

import math
import signal
import sys
import time

from companion.mavlink import budget
from companion.core import kinematics
from companion.mavlink import samples
from companion.runtime.clock import MonotonicClock, ScaledClock
from companion.settings.config import Config
from companion.core.control import control_step, feedforward_accel
from companion.settings.core_config import control_config
from companion.flight import feasibility
from companion.mavlink.link import Endpoint, Link, LinkConfigError
from companion.settings.params import ConfigError
from companion.runtime.rate import Overload, RateScheduler
from companion.flight.step import Core
from companion.mavlink.signing import SigningKeyError, SigningSession
from companion.core.trajectories import make_trajectory


#: The fastest ``--speedup`` a socket flight accepts. At 100x a 50 Hz cycle has 0.2 ms of wall time,
#: about what one cycle's own work takes here: measured on the 2-core machine (short mission, --sim),
#: 20x flew clean, 50x overloaded (missed deadlines, a telemetry failsafe), 100x lost the autopilot,
#: 1e6 ran no cycle at all. Below the bound, what a machine cannot carry is reported as overload.
MAX_SPEEDUP = 100.0


def speedup_problem(speedup: float) -> str:
    """Why ``--speedup`` cannot be used ("" when it can)."""
    if not (math.isfinite(speedup) and 0.0 < speedup <= MAX_SPEEDUP):
        return (f"--speedup {speedup:g}: must be above 0 and at most {MAX_SPEEDUP:g} (at {MAX_SPEEDUP:g}x a "
                f"50 Hz cycle has 0.2 ms of wall time, about what a cycle costs; lower it)")
    return ""


def make_clock(speedup: float):
    return MonotonicClock() if speedup == 1.0 else ScaledClock(speedup)


def make_core(cfg: Config) -> Core:
    arm = cfg.arm.geometry
    ctrl = control_config(cfg)
    return Core(forward=lambda q: kinematics.forward(q, arm),
                control=lambda q, h_d, hdot_d, dt: control_step(q, h_d, hdot_d, ctrl, dt),
                trajectory=make_trajectory(cfg.trajectory),
                accel=(lambda q, a: feedforward_accel(q, a, ctrl)) if cfg.gains.accel_ff else None)


def track_duration(cfg: Config, core: Core) -> float:
    """The tracking time, or ConfigError when neither the mission nor the trajectory has one."""
    d = cfg.mission.duration_s or core.trajectory.duration_s
    if not d:
        raise ConfigError(cfg.source, "mission.duration_s",
                          f"the {cfg.trajectory.name} trajectory is endless: set a tracking time")
    return d


def time_bound(cfg: Config, duration_s: float) -> float:
    """How long a flight with ``duration_s`` of tracking may take at most, boot to landing (clock s)."""
    fs = cfg.failsafe
    return 2 * fs.healthy_timeout_s + duration_s + 8 * fs.phase_timeout_s \
        + fs.arm_attempts * fs.arm_retry_interval_s


def check_feasible(cfg: Config, core: Core, duration_s: float, shifted: bool, service: bool = False):
    """``amm check``'s verdict (:func:`companion.flight.feasibility.check`); ConfigError naming the
    file and the first limit broken, with where and the value, when the mission cannot be flown."""
    verdict = feasibility.check(cfg, core, duration_s, shifted, service)
    if not verdict.feasible:
        raise ConfigError(cfg.source, verdict.first.key, f"infeasible mission (amm check): {verdict.problem}")
    return verdict


def endpoint_of(cfg: Config, from_command_line: bool) -> Endpoint:
    """``link.url`` parsed; a bad URL from a file is a ConfigError naming the file and key."""
    from companion.mavlink.link import LinkConfigError, parse_url
    try:
        return parse_url(cfg.link.url, cfg.link.baud)
    except LinkConfigError as err:
        if from_command_line:
            raise
        raise ConfigError(cfg.source, "link.url", str(err)) from None


def open_signing(cfg: Config) -> SigningSession | None:
    """The signing key and timestamp store, before anything is sent; ConfigError if unusable.

    The error names the configuration file, the key (``signing.key_file``)
    and the key file itself with what is wrong with it.
    """
    try:
        return SigningSession.open(cfg.signing, time.time())
    except SigningKeyError as err:
        key = "signing.key_file" if err.path == cfg.signing.key_file else "signing.timestamp_file"
        raise ConfigError(cfg.source, key, f"{err.path}: {err.problem}") from None


def signing_overrides(key_file: str | None) -> dict:
    """``--signing-key FILE``: signing on with that key (over the file's [signing])."""
    return {"signing": {"enabled": True, "key_file": key_file}} if key_file else {}


def watch_conflicts(cfg: Config, link):
    """The link as the runner sees it: watched for other controllers when configured."""
    if not cfg.conflicts.watch:
        return link
    from companion.mavlink.conflicts import ConflictMonitor, WatchedLink
    return WatchedLink(link, ConflictMonitor(cfg.conflicts.velocity_tolerance_mps))


def report_conflicts_to(runner) -> None:
    """Conflicts go to the runner's log (a warning line), the GCS (STATUSTEXT) and the report."""
    if hasattr(runner.link, "monitor"):
        runner.link.on_conflict = lambda c: runner.note("WARNING " + c.text)
        runner.link.monitor.in_control = (
            lambda mode: runner.profile is None or runner.profile.is_control_mode(mode))


def conflicts(runner) -> list:
    mon = getattr(runner.link, "monitor", None)
    return [] if mon is None else mon.report(runner.t_start)


def rejections(runner) -> dict:
    """What the receive path refused, by reason (the flight report's ``rejected``)."""
    st = runner.link.stats
    return {"bad_frames": st.bad_frames,                       # CRC, garbage, truncated
            "unsigned": getattr(st, "unsigned_rejected", 0),   # signing: unsigned, wrong key, replay
            "other_source": runner.flight.vehicle.ignored,     # not from the autopilot we fly
            "other_address": getattr(st, "other_address", 0),  # udpin: not from the autopilot's address
            "non_finite": runner.flight.estimator.rejected,    # NaN/inf position or attitude
            "frozen": runner.flight.estimator.frozen,          # repeated or reordered samples
            "time_jump": runner.flight.vehicle.time_jumps}     # time_boot_ms ahead of any clock: forged


def measured_sizes() -> budget.WireSizes:
    """The wire sizes of our messages, measured (:func:`companion.mavlink.samples.measured_sizes`)."""
    return samples.measured_sizes()


def fit_arm_rate(cfg: Config, endpoint: Endpoint | None) -> Config:
    """``cfg`` with ``servos.max_rate_hz`` lowered to what the link leaves room
    for (:func:`companion.mavlink.budget.arm_rate_hz`; at least
    ``servos.min_rate_hz``, at most the control rate): every cycle on a
    network link or a fast serial link, a few per second at 57600 baud."""
    import dataclasses
    s = cfg.servos
    highest = min(s.max_rate_hz, cfg.rate.control_hz)
    joints = len(s.joints) if s.enabled else 0
    plan = budget.Plan(control_hz=cfg.rate.control_hz, heartbeat_hz=cfg.link.heartbeat_hz,
                       joints=joints, joint_command_hz=highest, telemetry_hz=cfg.rate.telemetry_hz)
    baud = endpoint.baud if endpoint is not None and endpoint.kind == "serial" else None
    rate = budget.arm_rate_hz(plan, measured_sizes(), baud, cfg.link.budget_warn_fraction,
                              min(s.min_rate_hz, highest), highest)
    if rate == s.max_rate_hz:
        return cfg
    return dataclasses.replace(cfg, servos=dataclasses.replace(s, max_rate_hz=rate))


def check_budget(cfg: Config, endpoint: Endpoint) -> budget.Verdict:
    # On a direct servos.bus the arm commands do not use the MAVLink link.
    joints = len(cfg.servos.joints) if cfg.servos.enabled and not cfg.servos.direct else 0
    plan = budget.Plan(control_hz=cfg.rate.control_hz, heartbeat_hz=cfg.link.heartbeat_hz,
                       joints=joints, joint_command_hz=cfg.servos.max_rate_hz,
                       telemetry_hz=cfg.rate.telemetry_hz)
    baud = endpoint.baud if endpoint.kind == "serial" else None
    return budget.check(plan, measured_sizes(), baud, cfg.link.budget_warn_fraction,
                        cfg.link.budget_refuse_fraction)


def install_signals(runner, names=("SIGINT", "SIGTERM")) -> dict:
    """SIGINT/SIGTERM ask the runner to stop motion; a second one stops at once."""
    old = {}

    def handler(signum, _frame):
        name = signal.Signals(signum).name
        if runner.stop_reason:
            raise KeyboardInterrupt(name)
        runner.request_stop(name)

    for name in names:
        sig = getattr(signal, name)
        try:
            old[sig] = signal.signal(sig, handler)
        except ValueError:   # not the main thread (tests): no handlers
            pass
    return old


def restore_signals(old: dict) -> None:
    for sig, h in old.items():
        signal.signal(sig, h)


#: A loop that missed this share of its deadlines over the last second of
#: clock time cannot keep up: it is reported as overload.
OVERLOAD_FRACTION = 0.25
MAX_OVERLOAD_NOTES = 10


class OverloadGuard:
    """Missed deadlines reported as what they are: the machine cannot keep up.

    Judged once the loop has run for a whole window (the scheduler's
    ``window_s``). When the share of missed deadlines in the window reaches
    ``fraction`` an overload episode starts (it ends after a whole window
    without a missed deadline); each is noted on stderr and in the runner's
    notes (``overload: the machine cannot keep up ...``, at most
    ``MAX_OVERLOAD_NOTES``) and kept in ``events`` as (clock time,
    :class:`Overload`). It decides nothing about the flight; it tells the
    runner (``runner.overload(active, text)``) when an episode starts and
    ends, so that a telemetry failsafe meanwhile is reported as overload."""

    def __init__(self, runner, sched: RateScheduler, fraction: float = OVERLOAD_FRACTION) -> None:
        self.runner, self.sched, self.fraction = runner, sched, fraction
        self.t0 = sched.clock.now()
        self.events: list = []
        self.worst: Overload | None = None
        self._in_episode = False

    def text(self, ov: Overload) -> str:
        speedup = getattr(self.sched.clock, "speedup", 1.0)
        at = f" at --speedup {speedup:g}" if speedup != 1.0 and math.isfinite(speedup) else ""
        return (f"overload: the machine cannot keep up with {1.0 / self.sched.period_s:g} Hz{at}: "
                + ov.text(self.sched.period_s))

    @property
    def overloaded(self) -> bool:
        """Inside an overload episode now."""
        return self._in_episode

    def __call__(self) -> None:
        sched = self.sched
        now = sched.clock.now()
        if now - self.t0 < sched.window_s:
            return
        missed = sched.missed_in_window         # counted as it goes: no Overload built per cycle
        if missed == 0 and self._in_episode:
            self._in_episode = False            # a whole window on time: the episode is over
            self._tell(False, "")
        due = sched.due_in_window
        if (missed / due if due else 0.0) < self.fraction:
            return
        ov = sched.overload()
        if self.worst is None or ov.fraction > self.worst.fraction:
            self.worst = ov
        if not self._in_episode:
            self._in_episode = True
            self.events.append((now, ov))
            self._tell(True, self.text(ov))
            if len(self.events) <= MAX_OVERLOAD_NOTES:
                self.runner.note(self.text(ov))

    def _tell(self, active: bool, text: str) -> None:
        """The flight step hears of the episode through its inbox (FlightLoop.overload)."""
        tell = getattr(self.runner, "overload", None)
        if callable(tell):
            tell(active, text)

    def report(self) -> dict:
        """For a flight summary (``overload``): episodes, missed deadlines, the worst window."""
        return {"episodes": len(self.events), "missed_deadlines": self.sched.overruns,
                "cycles": self.sched.cycles, "worst_window": None if self.worst is None else
                {"missed": self.worst.missed, "due": self.worst.due,
                 "worst_late_ms": self.worst.worst_late_s * 1e3},
                "first_s": self.events[0][0] if self.events else None}


def run(runner, clock, rate_hz: float, until_s: float, after_cycle=None) -> RateScheduler:
    """Drive ``runner`` on a fixed grid until it is done or ``until_s`` (clock time);
    overload is watched (:class:`OverloadGuard`, the returned scheduler's ``guard``)."""
    sched = RateScheduler(clock, rate_hz)
    sched.guard = OverloadGuard(runner, sched)
    while not runner.finished and clock.now() < until_s:
        sched.wait()
        sched.guard()
        runner.step()
        if after_cycle is not None:
            after_cycle(runner, sched)
    return sched


def wall_wait(dt: float) -> None:
    """Let ``dt`` seconds of wall time pass (the real link's ``wait``)."""
    time.sleep(dt)


def stderr_note(t: float, text: str) -> None:
    print(f"[{t:8.2f} s] {text}", file=sys.stderr, flush=True)


def open_link(cfg: Config, endpoint: Endpoint, clock, signing, command: str):
    """The flight's link, opened (a listening port in use is refused here, before anything
    is sent): the Link, or None after one line on stderr naming ``command``."""
    raw = Link(endpoint, clock, source_component=cfg.link.source_component,
               reconnect_interval_s=cfg.link.reconnect_interval_s, signing=signing,
               peer_switch_s=cfg.link.peer_switch_s)
    try:
        raw.open()
    except LinkConfigError as err:
        raw.close()
        print(f"{command}: {err}", file=sys.stderr)
        return None
    return raw
