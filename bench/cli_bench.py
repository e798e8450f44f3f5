"""Start-up of the command lines: ``ftgn --help`` and friends, the median of a few runs.

A user types ``--help`` more than anything else; it must not load torch (issue #30: 2.7-3.2 s
when every command module was imported at start-up). Each command runs as a user runs it, the
installed script in a fresh process.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

HELP_TARGET_S = 0.5
RUNS = 5


def _median_s(args: list[str], runs: int = RUNS) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(args, capture_output=True, check=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_cli_startup() -> list[tuple[str, str, str]]:
    """Rows: median wall time of each start-up command over :data:`RUNS` runs."""
    bin_dir = Path(sys.executable).parent
    rows = []
    for tool, args in (("ftgn", ["--help"]), ("ftgn", ["--version"]), ("ftgn-prep", ["--help"]),
                       ("ftgn", ["train", "--help"])):  # fmt: skip
        s = _median_s([str(bin_dir / tool), *args])
        target = f"target ≤ {HELP_TARGET_S} s" if args != ["train", "--help"] else "loads torch"
        rows.append((f"{tool} {' '.join(args)}", f"{s:.2f} s", f"median of {RUNS}; {target}"))
    return rows
