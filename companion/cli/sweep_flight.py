"""One deterministic lockstep flight for ``amm sweep`` and ``amm fly --sim --lockstep``.

The only module through which the sweep reaches the flight code and the
mock: building both configurations from overrides (checked by their own
declarations), the seed, flying, scoring. Both commands go through
:func:`mock_config` and :func:`fly`, so the command line printed for a
sweep's flight reproduces its numbers exactly.

A flight's seed ``s`` sets the mock's three random streams: wind gusts
``3 s``, sensor noise ``3 s + 1``, link faults ``3 s + 2``. The flight runs
with the mock's link faults on (nothing changes while ``[faults]`` is all
zero) until its clock bound, or until ``timeout_s`` of wall time, which is
recorded as the flight's error.
"""

from __future__ import annotations

import dataclasses
import resource
import time

from companion.cli.lockstep import fly_lockstep
from companion.runtime import app
from companion.settings.config import Config, load_config
from companion.settings.params import ConfigError
from companion.sweep.keys import assign, check_key, parse_key, split_assignment
from companion.sweep.metrics import METRICS, TrackStats, flight_metrics


class FlightTimeout(RuntimeError):
    """The flight took more wall time than its sweep allows."""


def companion_root() -> type:
    return Config


def mock_root() -> type:
    from sitl_mock import MockConfig
    return MockConfig


def companion_base(mission: str) -> Config:
    return load_config(mission)


def mock_base():
    from sitl_mock import load_config as mock_load
    return mock_load()


def seed_overrides(seed: int) -> dict:
    return {"wind": {"seed": 3 * seed}, "noise": {"seed": 3 * seed + 1}, "faults": {"seed": 3 * seed + 2}}


def companion_assignments(base: Config, texts: list[str], overrides: dict | None = None,
                          source: str = "--set") -> dict:
    """``KEY=VALUE`` texts (``--set``) added to nested ``overrides`` of the companion's config."""
    over = dict(overrides or {})
    for text in texts:
        name, value = split_assignment(text, source)
        key = parse_key(name, source, target="companion")
        check_key(key, Config, source)
        assign(base, key, value, over, source)
    return over


def mock_config(texts: list[str], seed: int | None, cfg: Config, source: str = "--mock-set"):
    """The mock's config for a lockstep flight of ``cfg`` from ``KEY=VALUE`` texts and a seed."""
    base, root, over = mock_base(), mock_root(), {}
    for text in texts:
        name, value = split_assignment(text, source)
        key = parse_key(name, source, target="mock")
        check_key(key, root, source)
        assign(base, key, value, over, source)
    return build_mock(over, seed, cfg, source)


def build_mock(overrides: dict, seed: int | None, cfg: Config, source: str):
    """The shipped mock config with the autopilot flavour of ``cfg`` (as ``amm fly --sim``),
    ``overrides`` and the seed's streams, checked by the mock's declarations."""
    from sitl_mock import MockConfig
    from sitl_mock.config import ConfigError as MockConfigError, build
    table = _merge(dataclasses.asdict(mock_base()), {"autopilot": {"profile": _flavour(cfg)}})
    table = _merge(table, overrides)
    if seed is not None:
        table = _merge(table, seed_overrides(seed))
    try:
        return build(MockConfig, table, file=source)
    except MockConfigError as err:      # the mock's own error, as ours: the same file and key
        raise ConfigError(err.file, err.key, err.problem) from None


def fly(cfg: Config, mock, *, until_s: float, logs=None, tlog=None, each=None, on_note=None, bus=None):
    """Fly ``cfg`` against ``mock`` in lockstep (link faults on); returns the runner
    (``bus``: the opened direct servos.bus, if ``cfg`` names one)."""
    return fly_lockstep(cfg, mock, until_s=until_s, each=each, logs=logs, tlog=tlog, faults=True,
                        on_note=on_note, bus=bus)


def check_point(mission: str, companion: dict, mock: dict, seed: int) -> None:
    """Build both configurations of a flight (ConfigError if either refuses)."""
    cfg = load_config(mission, companion or None)
    app.track_duration(cfg, app.make_core(cfg))
    try:
        build_mock(mock, seed, cfg, "mock")
    except ConfigError as err:
        raise ConfigError(err.file, f"mock.{err.key}", err.problem) from None


def fly_point(mission: str, companion: dict, mock: dict, seed: int, timeout_s: float) -> dict:
    """One sweep flight: its metrics, ``error`` ("" when it flew), its wall and CPU time, peak memory."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        cfg = load_config(mission, companion or None)
        core = app.make_core(cfg)
        duration = app.track_duration(cfg, core)
        feasible(cfg, core, duration)       # as amm fly: an infeasible point is not flown
        m = build_mock(mock, seed, cfg, "mock")
        stats = TrackStats(tuple(cfg.limits.vel_max_flu) + (cfg.limits.yaw_rate_max,)
                           + tuple(cfg.limits.joint_rate_max), *_joint_range(cfg))
        deadline = t0 + timeout_s

        def each(_runner, _lk):
            if time.perf_counter() > deadline:
                raise FlightTimeout(f"more than {timeout_s:g} s of wall time")

        runner = fly(cfg, m, until_s=app.time_bound(cfg, duration), logs=stats, each=each)
        summary = runner.summary()
        row = flight_metrics(summary, stats, summary.get("elapsed_s"))
        row["error"] = ""
    except Exception as err:            # recorded in the table; never stops the sweep
        row = {k: None for k in METRICS}
        row["error"] = f"{type(err).__name__}: {err}"
    row["compute_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    row["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return row


#: The check's verdict by what it depends on: the companion's configuration without the lead
#: (amm check leaves it out). A sweep's points that vary only the mock or the lead share one check
#: (tenths of a second each).
_CHECKED: dict = {}


def feasible(cfg: Config, core, duration: float) -> None:
    """``amm check`` of a sweep's flight (ConfigError, recorded as the point's error, when infeasible)."""
    key = (cfg.source, dataclasses.replace(cfg, gains=dataclasses.replace(cfg.gains, t_lead_s=0.0)), duration)
    if key not in _CHECKED:
        try:
            app.check_feasible(cfg, core, duration, cfg.mission.shift_to_start)
            _CHECKED[key] = None
        except ConfigError as err:
            _CHECKED[key] = err
    if _CHECKED[key] is not None:
        raise _CHECKED[key]


def _joint_range(cfg: Config):
    lo, hi = list(cfg.arm.joint_min), list(cfg.arm.joint_max)
    if cfg.servos.enabled:
        for j, cal in enumerate(cfg.servos.joints[:3]):
            lo[j], hi[j] = max(lo[j], cal.min_rad), min(hi[j], cal.max_rad)
    return tuple(lo), tuple(hi)


def _flavour(cfg: Config) -> str:
    return cfg.profile.autopilot if cfg.profile.autopilot != "auto" else "ardupilot"


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
