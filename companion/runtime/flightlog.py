"""Flight logs: the .tlog of all MAVLink traffic and a CSV of every cycle.

``.tlog`` is the format of MAVProxy and QGroundControl, read by pymavlink's
``mavlogdump.py``, MAVExplorer and UAV Log Viewer: for every frame, an
8-byte big-endian timestamp in microseconds since the Unix epoch, then the
raw frame. Both directions go in, in the order they happened.

Flush policy: both files are buffered and flushed when a write finds the
last flush more than ``flush_interval_s`` (1 s, clock time) old, and on
close. A crash or SIGKILL loses at most the last second; every earlier
record is complete (records are written whole, a torn last record is
skipped by mavlogdump's robust parser and by CSV readers).
"""

from __future__ import annotations

import csv
import math
import struct
from pathlib import Path

_USEC = struct.Struct(">Q")
CSV_FIELDS = ("t_s", "phase", "hd_x", "hd_y", "hd_z", "h_x", "h_y", "h_z",
              "e_x", "e_y", "e_z", "u_l", "u_m", "u_n", "omega", "dq1", "dq2", "dq3",
              "q1", "q2", "q3", "q1_cmd", "q2_cmd", "q3_cmd", "saturated", "period_ms", "reason")


class _TimedFlush:
    """The flush policy above, once for both files: ``_wrote(t)`` after each
    record, with the record's time."""

    _fh = None

    def __init__(self, flush_interval_s: float) -> None:
        self.flush_interval_s = flush_interval_s
        self._last_flush = None

    def _wrote(self, t_s: float) -> None:
        if self._last_flush is None:
            self._last_flush = t_s
        elif t_s - self._last_flush >= self.flush_interval_s:
            self._fh.flush()
            self._last_flush = t_s

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    @property
    def size(self) -> int:
        """Bytes written to the current file."""
        return self._fh.tell() if self._fh is not None else 0

    def reopen(self, path: str | Path) -> None:
        """Go on in a new file (a new log folder): the old one is closed whole."""
        self.close()
        self.path = Path(path)
        self._open()
        self._last_flush = None


class TlogWriter(_TimedFlush):
    def __init__(self, path: str | Path, flush_interval_s: float = 1.0) -> None:
        super().__init__(flush_interval_s)
        self.path = Path(path)
        self._open()
        self.frames = 0

    def _open(self) -> None:
        self._fh = self.path.open("wb")

    def write(self, unix_time_s: float, frame: bytes) -> None:
        if self._fh is None:
            return
        self._fh.write(_USEC.pack(int(unix_time_s * 1e6)))
        self._fh.write(frame)                   # bytes or bytearray, written as it is
        self.frames += 1
        self._wrote(unix_time_s)


def _fmt(x) -> str:
    if isinstance(x, float):
        return "nan" if math.isnan(x) else f"{x:.6g}"
    return str(x)


class CycleCsv(_TimedFlush):
    """One row per control cycle (:data:`CSV_FIELDS`)."""

    def __init__(self, path: str | Path, flush_interval_s: float = 1.0) -> None:
        super().__init__(flush_interval_s)
        self.path = Path(path)
        self._open()
        self.rows = 0

    def _open(self) -> None:
        self._fh = self.path.open("w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(CSV_FIELDS)

    def write(self, log) -> None:
        """A sink of the flight step's :class:`companion.flight.intents.CycleLog`."""
        self.row(log.t_s, log.phase, log.h_d, log.h, log.e, log.v, log.q_arm, log.saturated,
                 log.period_s, log.reason, log.q_cmd)

    def row(self, t_s: float, phase: str, h_d, h, e, v, q_arm, saturated: bool,
            period_s: float, reason: str, q_cmd=(math.nan,) * 3) -> None:
        if self._fh is None:
            return
        nums = (*h_d, *h, *e, *v, *q_arm, *q_cmd)
        period_ms = period_s * 1e3
        if len(nums) == _NUMS and type(t_s) is float and type(period_ms) is float \
                and all(type(x) is float for x in nums):
            # the common row, formatted at once: the same text csv.writer makes of _fmt's fields
            self._fh.write(_ROW % (t_s, _field(phase), *nums, int(bool(saturated)), period_ms,
                                   _field(reason)))
        else:
            self._w.writerow([_fmt(t_s), phase, *map(_fmt, h_d), *map(_fmt, h), *map(_fmt, e),
                              *map(_fmt, v), *map(_fmt, q_arm), *map(_fmt, q_cmd), int(bool(saturated)),
                              _fmt(period_ms), reason])
        self.rows += 1
        self._wrote(t_s)


#: The numbers of a row between ``phase`` and ``saturated``: h_d, h, e (3 each), v (7), q_arm, q_cmd (3 each).
_NUMS = 22
#: One row of floats as csv.writer writes it ("%.6g" is ``_fmt``'s f"{x:.6g}"; nan is "nan" either way).
_ROW = "%.6g,%s," + "%.6g," * _NUMS + "%d,%.6g,%s\r\n"


def _field(text: str) -> str:
    """A text field as csv.writer (QUOTE_MINIMAL) writes it."""
    if "," in text or '"' in text or "\r" in text or "\n" in text:
        return '"' + text.replace('"', '""') + '"'
    return text
