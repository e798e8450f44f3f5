"""OpenMP settings chosen by how busy the machine is; applied before torch is imported.

torch's CPU kernels run on an OpenMP team whose threads, by default, spin-wait at every barrier
(libgomp spins ~300,000 iterations before it sleeps). On a quiet machine that is usually the fast
choice: a training step issues thousands of small parallel regions, and a sleeping thread costs a
wake-up at each (a passive wait made the quiet step 1.5-1.7× slower in two of three runs here).
Beside other CPU-bound work it is the slow one: a team thread is preempted now and then and the
others spin on it, burning the very core it needs (1.7-3.8× slower beside one pure-Python loop,
20× beside two, where a passive wait stayed within 2× of the quiet step; README "OpenMP on a busy
machine"). So the ``ftgn`` command samples the machine for a moment before torch loads and asks
for a passive wait only when other work holds at least half a core. Values the user
sets win: only unset variables get a default, and OpenMP reads them once, when torch loads it.
``bench/busy_bench.py`` measures the three choices quiet and beside one and two competitors.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import MutableMapping

PASSIVE: dict[str, str] = {"OMP_WAIT_POLICY": "PASSIVE", "KMP_BLOCKTIME": "0"}
"""``OMP_WAIT_POLICY`` for libgomp (torch's Linux wheels) and any OpenMP runtime; ``KMP_BLOCKTIME``
for Intel's libiomp, which some builds use instead."""
BUSY_CORES = 0.5
"""Other work on at least this many cores at start-up makes the wait passive."""
SAMPLE_S = 0.1


def _cpu_times() -> tuple[float, float] | None:
    """(busy, total) jiffies of all CPUs from /proc/stat; None where there is none (not Linux)."""
    try:
        with open("/proc/stat") as f:
            fields = [float(x) for x in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    user, nice, system, idle, iowait, irq, softirq, steal = fields
    busy = user + nice + system + irq + softirq + steal  # steal: a core the host gave away
    return busy, busy + idle + iowait


def busy_cores(sample_s: float = SAMPLE_S) -> float | None:
    """Cores' worth of other work over ``sample_s`` seconds, while this process sleeps."""
    first = _cpu_times()
    time.sleep(sample_s)
    second = _cpu_times()
    if first is None or second is None or second[1] <= first[1]:
        return None
    share = (second[0] - first[0]) / (second[1] - first[1])
    return share * (os.cpu_count() or 1)


def apply_thread_defaults(
    environ: MutableMapping[str, str] | None = None, *, busy: float | None = None
) -> dict[str, str]:
    """Set :data:`PASSIVE`'s variables that are unset when other work holds :data:`BUSY_CORES`
    (``busy``, measured by :func:`busy_cores` when None); returns what was set. A no-op once
    torch is imported (OpenMP has read its settings) or when the user set a wait policy."""
    env: MutableMapping[str, str] = os.environ if environ is None else environ
    if environ is None and "torch" in sys.modules:
        return {}
    if "OMP_WAIT_POLICY" in env or "GOMP_SPINCOUNT" in env:
        return {}
    load = busy_cores() if busy is None else busy
    if load is None or load < BUSY_CORES:
        return {}
    applied = {k: v for k, v in PASSIVE.items() if k not in env}
    env.update(applied)
    return applied
