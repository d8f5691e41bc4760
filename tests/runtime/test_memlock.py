"""``amm serve`` locks its memory at start when the limit allows, and says what it did
(issue 20, item 11: the unit's LimitMEMLOCK=infinity did nothing). Child processes, so
this test process is never locked itself."""

from __future__ import annotations

import resource
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.helpers import proc  # noqa: F401 (fixture)

ROOT = Path(__file__).resolve().parents[2]
PROBE = ("from companion.runtime.memlock import lock_memory, locked_kb; "
         "print(lock_memory()); print('VmLck', locked_kb())")
pytestmark = pytest.mark.timeout(60)


def run(limit):
    def set_limit():
        resource.setrlimit(resource.RLIMIT_MEMLOCK, (limit, limit))
    p = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, capture_output=True, text=True, timeout=30,
                       preexec_fn=set_limit, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert p.returncode == 0, p.stderr
    return p.stdout.splitlines()


def can_raise_the_limit() -> bool:
    _soft, hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    return hard == resource.RLIM_INFINITY


@pytest.mark.skipif(not can_raise_the_limit(), reason="RLIMIT_MEMLOCK's hard limit is finite here "
                                                     "(a container or no CAP_SYS_RESOURCE): cannot unlimit it")
def test_with_an_unlimited_memlock_the_memory_is_locked():
    said, vmlck = run(resource.RLIM_INFINITY)
    assert said.startswith("memory locked (mlockall)"), said
    assert int(vmlck.split()[1]) > 1000               # kB: the interpreter's pages, locked


def test_with_a_finite_memlock_it_runs_unlocked_and_says_why():
    said, vmlck = run(8 * 1024 * 1024)
    assert said.startswith("memory not locked: RLIMIT_MEMLOCK is 8192 kB"), said
    assert vmlck.split()[1] == "0"


def test_the_lock_is_asked_of_mlockall_when_the_limit_is_unlimited():
    """Where the limit cannot be unlimited (here), pretend it is: the call reaches the C
    library's mlockall, which refuses past the real 8 MB limit, and that is said."""
    probe = ("import resource; from companion.runtime import memlock; "
             "memlock.resource = type('R', (), {'RLIMIT_MEMLOCK': 8, 'RLIM_INFINITY': -1, "
             "'getrlimit': staticmethod(lambda _k: (-1, -1))}); print(memlock.lock_memory())")
    p = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=30,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    said = p.stdout.strip()
    assert said.startswith("memory locked (mlockall)") or said.startswith("memory not locked: mlockall failed"), \
        (said, p.stderr)


def test_serve_says_at_start_whether_its_memory_is_locked(proc):
    p = proc(["serve", "--config", "missions/short.toml", "--connect", "udpout:127.0.0.1:15986"])
    assert p.wait_line("memory", 30), p.lines
    line = next(x for x in p.lines if "memory" in x)
    assert "memory locked" in line or "memory not locked" in line, line
