"""OpenMP settings that degrade gracefully on a busy machine; applied before torch is imported.

torch's CPU kernels run on an OpenMP team whose threads, by default, spin-wait at every barrier
(libgomp spins ~300,000 iterations before it sleeps). Beside another CPU-bound process, one team
thread is preempted now and then and the others spin on it, burning the very core it needs; a
training step issues thousands of small parallel regions, so each preemption is paid again and
again (issue #15 §5 measured a 10× slower step beside one pure-Python loop). A passive wait policy
makes a waiting thread sleep instead: a little slower on an idle machine, far faster on a busy one
(``bench/busy_bench.py`` measures both). Values the user sets win: only unset variables get a
default, and OpenMP reads them once, when torch loads it.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

DEFAULTS: dict[str, str] = {"OMP_WAIT_POLICY": "PASSIVE", "KMP_BLOCKTIME": "0"}
"""``OMP_WAIT_POLICY`` for libgomp (torch's Linux wheels) and any OpenMP runtime; ``KMP_BLOCKTIME``
for Intel's libiomp, which some builds use instead."""


def apply_thread_defaults(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Set each of :data:`DEFAULTS` that is unset; returns what was set. A no-op (and a warning
    nowhere: nothing breaks) once torch is already imported, when OpenMP has read its settings."""
    env: MutableMapping[str, str] = os.environ if environ is None else environ
    if environ is None and "torch" in sys.modules:
        return {}
    applied = {k: v for k, v in DEFAULTS.items() if k not in env}
    env.update(applied)
    return applied
