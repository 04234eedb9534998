"""How many CPU threads torch may use: one rule for ``predict``, ``regrasp`` and
``evaluate`` (their ``--threads``).

torch starts one thread per core. On a machine where other jobs hold cores that
oversubscribes them: the prediction's many small tensor operations then wait for a
descheduled thread at every step, and a prediction took twice as long on two threads as on
one (docs/prediction.md, Speed). So the default, ``--threads 0``, is the number of cores
free now: those this process may run on (its CPU affinity) less the other jobs' load, the
one-minute load average, at least one. A positive count is taken as it is.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from stableplace.errors import StableplaceError

#: ``--threads`` value that asks for :func:`free_cores`.
AUTO = 0


#: cgroup v2's CPU quota of this process's container ("max" or "QUOTA PERIOD").
CPU_MAX = "/sys/fs/cgroup/cpu.max"


def usable_cores() -> int:
    """Cores this process may run on: its CPU affinity where the OS has one, or all, and
    no more than its container's CPU quota (cgroup v2) where it has one."""
    if hasattr(os, "sched_getaffinity"):
        cores = len(os.sched_getaffinity(0))
    else:
        cores = os.cpu_count() or 1
    try:
        quota, period = Path(CPU_MAX).read_text().split()[:2]
        if quota != "max":
            cores = min(cores, math.ceil(int(quota) / int(period)))
    except (OSError, ValueError):
        pass
    return max(cores, 1)


def free_cores(load: float | None = None) -> int:
    """Usable cores that other jobs leave free: :func:`usable_cores` minus the one-minute
    load average (``load``, default the OS's; rounded), at least 1.

    The load average counts this process too once it has run for a while, so a long job
    that asks again later may get one thread less than it started with; the commands ask
    once, at start.
    """
    if load is None:
        try:
            load = os.getloadavg()[0]
        except (AttributeError, OSError):    # no load average (Windows): assume idle
            load = 0.0
    return max(1, usable_cores() - round(load))


def resolve_threads(requested: int, sharers: int = 1) -> int:
    """torch threads for ``--threads requested``: itself when positive; for
    :data:`AUTO`, :func:`free_cores` shared among ``sharers`` processes (an evaluation's
    workers), at least 1 each. Negative counts are a one-line error."""
    if requested < 0:
        raise StableplaceError(f"--threads must be 0 (the free cores) or more, got {requested}")
    if requested > 0:
        return requested
    return max(1, free_cores() // max(sharers, 1))


def use_threads(requested: int, sharers: int = 1) -> int:
    """Set torch's intra-op threads to :func:`resolve_threads` and return the count."""
    import torch
    count = resolve_threads(requested, sharers)
    torch.set_num_threads(count)
    return count
