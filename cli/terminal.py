"""One console for each stream, one-line messages, and progress that works off a terminal (plain
log lines at an interval instead of a live bar)."""

from __future__ import annotations

import time

from rich.console import Console
from rich.markup import escape

console = Console()


err_console = Console(stderr=True)


def print_error(message: str) -> None:
    """The one line of a failure, on stderr, never wrapped."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)


def print_warning(message: str) -> None:
    err_console.print(f"[yellow]warning:[/] {escape(message)}", highlight=False, soft_wrap=True)


PLAIN_LOG_INTERVAL_S = 30.0
"""Off a terminal (nohup, a batch scheduler, CI), a plain progress line at most this often."""


def interactive(out: Console) -> bool:
    """Rich bars on a terminal; plain log lines anywhere else (a redraw is no use in a log)."""
    return out.is_terminal


def clock(seconds: float) -> str:
    """``H:MM:SS`` of a duration."""
    s = max(round(seconds), 0)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class PlainLog:
    """Plain progress lines for a log file: at most one per :data:`PLAIN_LOG_INTERVAL_S`
    (read when the log starts), the last one always; each names the work done, the rate and
    the ETA, measured from the start of this log."""

    def __init__(self, out: Console, total: int, done: int = 0, unit: str = "steps") -> None:
        self.out = out
        self.total = total
        self.unit = unit
        self.start_done = done
        self.interval_s = PLAIN_LOG_INTERVAL_S
        self.t0 = time.perf_counter()
        self.last_print: float | None = None

    def due(self, done: int) -> bool:
        now = time.perf_counter()
        if done >= self.total or self.last_print is None:
            return True
        return now - self.last_print >= self.interval_s

    def eta(self, done: int) -> str:
        """The remaining time at the rate of this log so far; ``?`` before any progress."""
        if done >= self.total:
            return clock(0.0)
        gained = done - self.start_done
        if gained <= 0:
            return "?"
        elapsed = time.perf_counter() - self.t0
        return clock(elapsed / gained * max(self.total - done, 0))

    def skip(self, count: int) -> None:
        """``count`` units done without work (a resumed build's reused shards): they count as
        done but not toward the rate, so the ETA is not the reused part's near-zero time."""
        self.start_done += count

    def line(self, done: int, *parts: str) -> None:
        """Print ``<unit> done/total (p%) | parts | ETA`` when due."""
        if not self.due(done):
            return
        self.last_print = time.perf_counter()
        pct = 100.0 * done / max(self.total, 1)
        text = " | ".join([f"{self.unit} {done}/{self.total} ({pct:.0f}%)", *parts,
                           f"ETA {self.eta(done)}"])  # fmt: skip
        self.out.print(text, highlight=False, soft_wrap=True, markup=False)
