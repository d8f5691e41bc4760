"""Keep the service's memory out of swap: ``mlockall`` at start (issue 20, item 11).

The systemd unit sets ``LimitMEMLOCK=infinity`` so that the service may lock
its pages; this is what uses it. :func:`lock_memory` calls the C library's
``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes: every page the process
has and will have stays in RAM, so the control loop never waits for a page
to come back from swap (a Raspberry Pi's swap is an SD card). It locks only
when the limit is unlimited: with a finite ``RLIMIT_MEMLOCK`` (8 MB from a
shell) MCL_FUTURE would make a later allocation past the limit fail, so the
service then runs unlocked and says so. Nothing here is fatal; the result is
one line of the log.
"""

from __future__ import annotations

import ctypes
import os
import resource

#: mlockall's flags on Linux (x86, ARM; asm-generic/mman-common.h).
MCL_CURRENT, MCL_FUTURE = 1, 2


def locked_kb() -> int | None:
    """VmLck of this process (kB), or None where /proc has no such line."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def lock_memory() -> str:
    """Lock all of the process's memory if the limit allows; the result, for the log."""
    soft, _hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft != resource.RLIM_INFINITY:
        return (f"memory not locked: RLIMIT_MEMLOCK is {soft // 1024} kB, not unlimited "
                f"(the systemd unit sets LimitMEMLOCK=infinity); pages may be swapped out")
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        rc = libc.mlockall(MCL_CURRENT | MCL_FUTURE)
    except (OSError, AttributeError) as err:
        return f"memory not locked: mlockall unavailable ({err})"
    if rc != 0:
        return f"memory not locked: mlockall failed: {os.strerror(ctypes.get_errno())}"
    kb = locked_kb()
    return "memory locked (mlockall): " + (f"{kb / 1024:.1f} MB resident, none of it can be swapped out"
                                          if kb is not None else "no page can be swapped out")
