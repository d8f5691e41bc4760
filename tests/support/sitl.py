"""Real autopilots for the SITL tier (tests/sitl): ArduCopter SITL and PX4 SITL (SIH).

Each is found through an environment variable (``AMM_ARDUCOPTER``: the
``arducopter`` binary; ``AMM_PX4``: a PX4 SITL build folder with ``bin/px4`` and
``rootfs/``). ``.ci/run`` also reads the discovery file (``AMM_SITL_ENV``, default
``~/.config/amm/sitl.env``) and sets them for the tier's own pytest run; the
tests never read that file, so the normal suite never grows by the tier.

An instance starts from fresh parameters in its own scratch folder, in its own
session (process group), on its own instance ports, and is ended by that group.
A :class:`Watcher` is a second MAVLink client on another of the instance's
ports: it reads parameters and the vehicle's position without touching the
companion's link.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[2]


def arducopter_paths() -> tuple[Path, Path] | str:
    """(binary, default parameter file), or why the ArduCopter tier skips."""
    binary = os.environ.get("AMM_ARDUCOPTER", "")
    if not binary:
        return "AMM_ARDUCOPTER is not set (the path of an arducopter SITL binary; see docs/sitl.md)"
    b = Path(binary)
    if not (b.is_file() and os.access(b, os.X_OK)):
        return f"AMM_ARDUCOPTER={binary} is not an executable file"
    defaults = os.environ.get("AMM_ARDUCOPTER_DEFAULTS", "")
    if defaults:
        d = Path(defaults)
    else:       # build/sitl/bin/arducopter -> the source tree's copter defaults
        d = b.resolve().parents[3] / "Tools/autotest/default_params/copter.parm"
    if not d.is_file():
        return (f"no ArduCopter default parameters at {d}: set AMM_ARDUCOPTER_DEFAULTS "
                "(Tools/autotest/default_params/copter.parm of its source tree)")
    return b, d


def px4_paths() -> Path | str:
    """The PX4 SITL build folder, or why the PX4 tier skips."""
    build = os.environ.get("AMM_PX4", "")
    if not build:
        return "AMM_PX4 is not set (a PX4 SITL build folder with bin/px4 and rootfs/; see docs/sitl.md)"
    p = Path(build)
    if not (p / "bin" / "px4").is_file() or not (p / "rootfs").is_dir():
        return f"AMM_PX4={build} has no bin/px4 and rootfs/"
    return p


def port_free(port: int, kind: int = socket.SOCK_STREAM) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def end_group(proc: subprocess.Popen, grace_s: float = 5.0) -> None:
    """End ``proc``'s whole process group (it was started in its own session)."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    if proc.poll() is None:
        proc.wait(5.0)


def wait_tcp(port: int, deadline_s: float, proc: subprocess.Popen, log: Path) -> None:
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"the autopilot exited ({proc.returncode}) before serving tcp {port}: "
                               f"{tail(log)}")
        with socket.socket() as s:
            s.settimeout(0.5)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise RuntimeError(f"nothing served tcp 127.0.0.1:{port} within {deadline_s} s: {tail(log)}")


def tail(log: Path, n: int = 12) -> str:
    try:
        return " | ".join(log.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return "(no log)"


@dataclass
class Instance:
    """A running autopilot: the companion's URL, the watcher's URL, its process and folder."""
    name: str
    url: str                    # the companion's link
    watch_url: str              # a second MAVLink port of the same instance
    proc: subprocess.Popen
    folder: Path
    log: Path

    def stop(self) -> None:
        end_group(self.proc)

    def alive(self) -> bool:
        return self.proc.poll() is None


def start_arducopter(folder: Path, instance: int, extra_params: dict[str, float] | None = None,
                     speedup: float = 1.0) -> Instance:
    """ArduCopter SITL (quad ``+``), fresh parameters (``-w``: the eeprom wiped, the defaults
    loaded, then ``extra_params``), instance ``instance``: MAVLink on tcp 5760 + 10 N (the
    companion: SERIAL0) and 5762 + 10 N (the watcher: SERIAL1)."""
    found = arducopter_paths()
    assert not isinstance(found, str), found
    binary, defaults = found
    folder.mkdir(parents=True, exist_ok=True)
    parm = str(defaults)
    if extra_params:
        extra = folder / "extra.parm"
        extra.write_text("".join(f"{k} {v}\n" for k, v in extra_params.items()))
        parm += f",{extra}"
    base = 5760 + 10 * instance
    log = folder / "arducopter.log"
    cmd = [str(binary), "--model", "+", "--speedup", f"{speedup:g}", "--defaults", parm,
           "-I", str(instance), "-w"]
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=folder, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    inst = Instance("ArduCopter SITL", f"tcp:127.0.0.1:{base}", f"tcp:127.0.0.1:{base + 2}", proc, folder, log)
    try:
        wait_tcp(base, 60.0, proc, log)
    except BaseException:
        inst.stop()
        raise
    return inst


def free_arducopter_instance(start: int = 21) -> int:
    """An instance number whose tcp ports (5760 + 10 N .. + 3) are free (never N = 0: 5760)."""
    for n in range(start, start + 40):
        if all(port_free(5760 + 10 * n + k) for k in range(4)):
            return n
    raise RuntimeError("no free ArduCopter SITL instance ports")


class Watcher:
    """A second MAVLink client of a running instance: parameters and the vehicle's position."""

    def __init__(self, url: str, source_system: int = 245) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=source_system, source_component=190,
                                               autoreconnect=False)
        self.hb = None

    def heartbeat(self, timeout_s: float = 30.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if m is not None and m.get_srcComponent() == 1:
                self.hb = m
                self.target = (m.get_srcSystem(), 1)
                return m
        raise AssertionError(f"no autopilot HEARTBEAT on the watcher's link within {timeout_s} s")

    def param(self, name: str, timeout_s: float = 10.0) -> float:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.conn.mav.param_request_read_send(*self.target, name.encode(), -1)
            m = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            while m is not None and m.param_id != name:
                m = self.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is not None:
                return m.param_value
        raise AssertionError(f"the autopilot did not answer PARAM_REQUEST_READ {name} within {timeout_s} s")

    def stream_position(self, hz: float = 20.0) -> None:
        self.conn.mav.command_long_send(*self.target, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                        mavutil.mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / hz,
                                        0, 0, 0, 0, 0)

    def positions(self, seconds: float):
        """LOCAL_POSITION_NED samples for ``seconds`` of wall time: [(t_s, (n, e, d), speed)]."""
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = self.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if m is not None:
                out.append((m.time_boot_ms / 1000.0, (m.x, m.y, m.z), math.hypot(m.vx, m.vy)))
        return out

    def close(self) -> None:
        self.conn.close()


@dataclass
class Flight:
    rc: int
    summary: dict
    stderr: str

    def why(self, inst: Instance | None = None) -> str:
        lines = self.stderr.strip().splitlines()[-15:]
        out = f"amm fly exited {self.rc}; its last lines: " + " | ".join(lines)
        if inst is not None:
            out += f"; the autopilot's log: {tail(inst.log, 6)}"
        return out


def fly(args: list[str], timeout_s: float, out: Path) -> Flight:
    """``amm fly ARGS --json --out OUT`` in its own process group, bounded by ``timeout_s``."""
    import json
    import sys
    cmd = [sys.executable, "-m", "companion", "fly", *args, "--json", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        so, se = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        end_group(proc)
        so, se = proc.communicate()
        se += f"\n(test: amm fly did not end within {timeout_s} s and was ended)"
    try:
        summary = json.loads(so) if so.strip() else {}
    except ValueError:
        summary = {}
    return Flight(proc.returncode, summary, se)


def mock_prediction(mission: str, profile: str, out: Path) -> dict:
    """The mock's deterministic lockstep flight of the same mission: its summary."""
    f = fly(["--sim", "--lockstep", "--profile", profile, "--mission", mission, "--plots", "no"], 300.0, out)
    assert f.rc == 0 and f.summary, f.why()
    return f.summary


def mission_path(name: str) -> str:
    """A shipped mission by name, or a sweep mission (config/sweeps/missions/NAME.toml)."""
    p = ROOT / "config" / "sweeps" / "missions" / f"{name}.toml"
    return str(p) if p.is_file() else name


def px4_socket_free(i: int) -> bool:
    """PX4 instance ``i``'s command socket (``/tmp/px4-sock-i``, which its ``px4-*`` clients use)
    is not served. PX4 leaves the file behind when it is ended: a stale one is removed
    (without this, instances 3-9 were used up after seven flights)."""
    return unix_socket_free(Path(f"/tmp/px4-sock-{i}"))


def unix_socket_free(path: Path) -> bool:
    """No one accepts on the unix socket ``path``: True, and a stale file there is removed."""
    if not path.exists():
        return True
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(1.0)
        try:
            s.connect(str(path))
        except (ConnectionRefusedError, FileNotFoundError):
            pass
        except OSError:
            return False
        else:
            return False                # a running PX4 answers there
    try:
        path.unlink()
    except FileNotFoundError:
        pass
    except OSError:
        return False
    return True


def free_px4_instance(start: int = 3) -> int:
    """A PX4 instance (1-9) whose UDP ports are free: offboard 14540 + i (the companion's) and
    14580 + i, GCS 18570 + i (the watcher's), payload, gimbal and SIH display links; and whose
    command socket is not served (a stale one is removed)."""
    for i in range(start, 10):
        ports = (14540 + i, 14580 + i, 18570 + i, 14280 + i, 13030 + i, 19450 + i)
        if all(port_free(p, socket.SOCK_DGRAM) for p in ports) and px4_socket_free(i):
            return i
    raise RuntimeError("no free PX4 SITL instance (1-9)")


def start_px4(folder: Path, instance: int) -> Instance:
    """PX4 SITL with the SIH quadrotor (airframe sihsim_quadx), instance ``instance``, its
    working folder ``folder`` (new: fresh parameters, dataman and logs there, never in the
    build folder). The companion listens on udpin 14540 + i (PX4's onboard link sends
    there); the watcher talks to the GCS link's own port, 18570 + i."""
    build = px4_paths()
    assert not isinstance(build, str), build
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "px4.log"
    env = dict(os.environ, PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim")
    cmd = [str(build / "bin" / "px4"), "-d", "-i", str(instance), "-w", str(folder), str(build / "etc")]
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=folder, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True, env=env)
    inst = Instance("PX4 SITL (SIH)", f"udpin:127.0.0.1:{14540 + instance}",
                    f"udpout:127.0.0.1:{18570 + instance}", proc, folder, log)
    end = time.monotonic() + 60.0
    while time.monotonic() < end:           # rcS has run once the offboard link has started
        if proc.poll() is not None:
            raise RuntimeError(f"PX4 exited ({proc.returncode}) while starting: {tail(log)}")
        if "Startup script returned successfully" in log.read_text(errors="replace"):
            return inst
        time.sleep(0.2)
    inst.stop()
    raise RuntimeError(f"PX4 did not finish its startup script within 60 s: {tail(log)}")


def fly_until_tracking(url: str, mission: str, out: Path, deadline_s: float) -> tuple[subprocess.Popen, list]:
    """``amm fly`` against ``url`` in its own process group, read until it says ``-> track``:
    (the process, its stderr lines so far). The caller ends it (:func:`end_group`)."""
    import sys
    cmd = [sys.executable, "-m", "companion", "fly", "--connect", url, "--mission", mission,
           "--plots", "no", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    lines: list[str] = []
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line.rstrip())
        if "-> track" in line:
            return proc, lines
    end_group(proc)
    raise AssertionError("never reached tracking: " + " | ".join(lines[-15:]))
