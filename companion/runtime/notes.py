"""Notes for people, without a flood: a condition that repeats is said once, then summed up.

The flight step notes what happens; some conditions hold for many cycles
(no autopilot at all: every cycle said so, 980 lines in 25 s into the
journal). :class:`NoteThrottle` sits between the loop and where the notes
go (stderr, the journal): a note whose text, numbers aside, was said less
than ``window_s`` ago (clock time) is held back and counted; the first one
after the window goes out with how many were held back. So a repeated
condition costs at most one line per ``window_s``; a condition that stops
repeating has its last count said by :meth:`flush` (at the end of a run).
"""

from __future__ import annotations

import re
from typing import Callable

NUMBERS = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
WINDOW_S = 5.0
MAX_KINDS = 256              # distinct notes remembered (the oldest is forgotten first)


class NoteThrottle:
    def __init__(self, out: Callable[[float, str], None], window_s: float = WINDOW_S) -> None:
        self.out, self.window_s = out, window_s
        self._seen: dict = {}             # kind -> [t said, held back since, last text, last t]
        self.held = 0                     # notes held back so far (all kinds)

    def __call__(self, t: float, text: str) -> None:
        kind = NUMBERS.sub("#", text)
        e = self._seen.get(kind)
        if e is not None and t - e[0] < self.window_s:
            e[1] += 1
            e[2], e[3] = text, t
            self.held += 1
            return
        if e is not None and e[1]:
            text = f"{text} (and {e[1]} more like it in the last {t - e[0]:.0f} s)"
        self._seen.pop(kind, None)
        self._seen[kind] = [t, 0, text, t]
        while len(self._seen) > MAX_KINDS:
            self._seen.pop(next(iter(self._seen)))
        self.out(t, text)

    def flush(self) -> None:
        """Say the counts still held back (the run ends)."""
        for kind, e in list(self._seen.items()):
            if e[1]:
                self.out(e[3], f"{e[2]} (and {e[1] - 1} more like it before it)" if e[1] > 1 else e[2])
                e[1] = 0
