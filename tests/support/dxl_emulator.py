"""An emulated Dynamixel protocol 2.0 bus on a pty, for the tests: a few X-series servos.

Written from the protocol's description, sharing nothing with ROBOTIS' SDK (the
driver under test uses the SDK; this is the device): its own CRC-16 (polynomial
0x8005, initial value 0, not reflected), packet framing and parsing with byte
stuffing (FF FF FD in a packet's body is sent FF FF FD FD), and the
instructions ping (0x01), read (0x02), write (0x03), sync read (0x82) and
sync write (0x83), broadcast id 0xFE included. Each servo has a control table
(model number 0, id 7, torque enable 64, hardware error status 70, profile
velocity 112, goal position 116, present position 132) and follows its goal
with a first-order response (``tau_s``), limited by its profile velocity,
while its torque is on. Its time advances by ``step_s`` at each sync read
(one control cycle), so a lockstep flight sees the same servos as a
real-time one; with ``speedup`` it follows the wall clock instead (times the
flight's ``--speedup``: a real-time flight whose late cycles skip reads). Faults on demand: a stalled servo, a hardware error, corrupt
CRCs, a silent servo, the device unplugged (the pty's master closed).
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty

HEADER = bytes((0xFF, 0xFF, 0xFD, 0x00))
BROADCAST = 0xFE
PING, READ, WRITE, STATUS, SYNC_READ, SYNC_WRITE = 0x01, 0x02, 0x03, 0x55, 0x82, 0x83
ERR_INSTRUCTION, ERR_CRC, ERR_ACCESS, ALERT = 0x02, 0x03, 0x07, 0x80
MODEL_XM430_W350 = 1020
TORQUE, HW_ERROR, PROFILE_VELOCITY, GOAL, PRESENT = 64, 70, 112, 116, 132
UNITS_PER_TURN = 4096


def crc16(data: bytes, crc: int = 0) -> int:
    """The protocol 2.0 CRC: polynomial 0x8005, MSB first, initial 0, no final xor."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """FD after every FF FF FD of the instruction/parameter field."""
    out = bytearray()
    for b in body:
        out.append(b)
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd":
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd" and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1                    # the stuffed FD
        i += 1
    return bytes(out)


def packet(dxl_id: int, body: bytes) -> bytes:
    """A whole packet: header, id, length, the (stuffed) instruction and parameters, CRC."""
    body = stuff(body)
    n = len(body) + 2
    head = HEADER + bytes((dxl_id, n & 0xFF, n >> 8))
    crc = crc16(head + body)
    return head + body + bytes((crc & 0xFF, crc >> 8))


def parse(buf: bytearray) -> tuple[list, int]:
    """Packets in ``buf``: ([(id, instruction, params, crc_ok)], bytes consumed)."""
    out, i = [], 0
    while True:
        k = buf.find(HEADER[:3], i)
        if k < 0 or len(buf) < k + 7:
            return out, (k if k >= 0 else max(len(buf) - 2, i))
        if buf[k + 3] != 0x00:          # FF FF FD FD is stuffing, not a header
            i = k + 1
            continue
        n = buf[k + 5] | buf[k + 6] << 8
        end = k + 7 + n
        if n < 3 or n > 1024:
            i = k + 1
            continue
        if len(buf) < end:
            return out, k
        raw = bytes(buf[k:end])
        ok = crc16(raw[:-2]) == (raw[-2] | raw[-1] << 8)
        body = unstuff(raw[7:-2])
        out.append((raw[4], body[0], body[1:], ok))
        i = end


class Servo:
    def __init__(self, dxl_id: int, position: int) -> None:
        self.table = bytearray(256)
        self.table[0:2] = MODEL_XM430_W350.to_bytes(2, "little")
        self.table[6], self.table[7] = 52, dxl_id
        self.pos = float(position)
        self.set(GOAL, 4, position)
        self.set(PRESENT, 4, position)
        self.stalled = False
        self.silent = False

    @property
    def id(self) -> int:
        return self.table[7]

    def get(self, addr: int, size: int) -> int:
        return int.from_bytes(self.table[addr:addr + size], "little", signed=size == 4)

    def set(self, addr: int, size: int, value: int) -> None:
        self.table[addr:addr + size] = int(value).to_bytes(size, "little", signed=size == 4)

    def advance(self, dt: float, tau_s: float) -> None:
        if self.get(TORQUE, 1) and not self.stalled:
            goal = self.get(GOAL, 4)
            step = (goal - self.pos) * (1.0 - math.exp(-dt / tau_s))
            pv = self.get(PROFILE_VELOCITY, 4)
            if pv > 0:                  # 0.229 rev/min a unit
                cap = pv * 0.229 / 60.0 * UNITS_PER_TURN * dt
                step = max(-cap, min(cap, step))
            self.pos += step
        self.set(PRESENT, 4, int(round(self.pos)))


class DynamixelEmulator:
    """Servos ``ids`` on a fresh pty; ``device`` is the path the driver opens."""

    def __init__(self, ids=(1, 2, 3), position: int = 2048, tau_s: float = 0.03, step_s: float = 0.02,
                 speedup: float | None = None) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.device = os.ttyname(self.slave)
        self.servos = {i: Servo(i, position) for i in ids}
        self.tau_s, self.step_s, self.speedup = tau_s, step_s, speedup
        self._last_advance = time.monotonic()
        self.counts = {PING: 0, READ: 0, WRITE: 0, SYNC_READ: 0, SYNC_WRITE: 0, "bad_crc_in": 0}
        self.corrupt = False            # answer with a wrong CRC
        self.stray = False              # before the next sync read's answers: a late status with no data
        self.unplugged = False
        self.goals: list = []           # (sync reads so far, {id: goal}) of every goal change
        self._buf = bytearray()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    # --- the test's side ----------------------------------------------------------------

    def angle(self, dxl_id: int, zero: int = 2048) -> float:
        return (self.servos[dxl_id].get(PRESENT, 4) - zero) * 2.0 * math.pi / UNITS_PER_TURN

    def unplug(self) -> None:
        """The cable pulled: the pty's master closed (the driver's reads fail from now on)."""
        with self._lock:
            self.unplugged = True
            self._stop.set()
        self.thread.join(5.0)
        os.close(self.master)

    def close(self) -> None:
        if not self.unplugged:
            self._stop.set()
            self.thread.join(5.0)
            os.close(self.master)
            self.unplugged = True
        os.close(self.slave)

    # --- the device ------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready = select.select([self.master], [], [], 0.05)[0]
                if not ready:
                    continue
                data = os.read(self.master, 4096)
            except OSError:
                return
            with self._lock:
                if self.unplugged:
                    return
                self._buf += data
                packets, used = parse(self._buf)
                del self._buf[:used]
                for dxl_id, inst, params, ok in packets:
                    self._answer(dxl_id, inst, params, ok)

    def _send(self, dxl_id: int, error: int, params: bytes = b"") -> None:
        servo = self.servos[dxl_id]
        if servo.silent:
            return
        if servo.get(HW_ERROR, 1):
            error |= ALERT
        data = bytearray(packet(dxl_id, bytes((STATUS, error)) + params))
        if self.corrupt:
            data[-1] ^= 0x5A
        try:
            os.write(self.master, bytes(data))
        except OSError:
            pass

    def _targets(self, dxl_id: int) -> list:
        if dxl_id == BROADCAST:
            return list(self.servos)
        return [dxl_id] if dxl_id in self.servos else []

    def _answer(self, dxl_id: int, inst: int, params: bytes, ok: bool) -> None:
        if not ok:
            self.counts["bad_crc_in"] += 1
            for i in self._targets(dxl_id) if dxl_id != BROADCAST else []:
                self._send(i, ERR_CRC)
            return
        if inst in self.counts:
            self.counts[inst] += 1
        if inst == PING:
            for i in self._targets(dxl_id):
                s = self.servos[i]
                self._send(i, 0, bytes(s.table[0:2]) + bytes((s.table[6],)))
        elif inst == READ and dxl_id in self.servos:
            addr, size = params[0] | params[1] << 8, params[2] | params[3] << 8
            self._send(dxl_id, 0, bytes(self.servos[dxl_id].table[addr:addr + size]))
        elif inst == WRITE:
            addr, data = params[0] | params[1] << 8, params[2:]
            for i in self._targets(dxl_id):
                self._write(i, addr, data)
                if dxl_id != BROADCAST:
                    self._send(i, 0)
        elif inst == SYNC_READ:
            addr, size = params[0] | params[1] << 8, params[2] | params[3] << 8
            dt = self.step_s
            if self.speedup is not None:                    # the wall clock, scaled
                now = time.monotonic()
                dt, self._last_advance = (now - self._last_advance) * self.speedup, now
            for s in self.servos.values():
                s.advance(dt, self.tau_s)                   # one control cycle has passed
            if self.stray and params[4:]:
                self.stray = False
                self._send(params[4], 0)                    # as a write's answer arriving late
            for i in params[4:]:
                if i in self.servos:
                    self._send(i, 0, bytes(self.servos[i].table[addr:addr + size]))
        elif inst == SYNC_WRITE:
            addr, size = params[0] | params[1] << 8, params[2] | params[3] << 8
            rest = params[4:]
            for k in range(0, len(rest) - size, size + 1):
                if rest[k] in self.servos:
                    self._write(rest[k], addr, rest[k + 1:k + 1 + size])
        elif dxl_id in self.servos:
            self._send(dxl_id, ERR_INSTRUCTION)

    def _write(self, dxl_id: int, addr: int, data: bytes) -> None:
        s = self.servos[dxl_id]
        before = s.get(GOAL, 4)
        s.table[addr:addr + len(data)] = data
        if addr <= GOAL < addr + len(data) and s.get(GOAL, 4) != before:
            self.goals.append((self.counts[SYNC_READ], dxl_id, s.get(GOAL, 4)))
