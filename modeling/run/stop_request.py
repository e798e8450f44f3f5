"""Ctrl-C during training, turned into a stop after the current step."""

from __future__ import annotations

import signal
import threading
from typing import Any


class StopRequest:
    """Ctrl-C during training, made safe: the first SIGINT asks the loop to stop after the step
    it is in (a signal in the middle of an optimizer step would leave half-updated weights), the
    loop saves ``last.pt`` and raises :class:`Interrupted`; a second SIGINT stops at
    once (``KeyboardInterrupt``), keeping the last periodic checkpoint. Installed only in the main
    thread (a handler can be nowhere else) and where SIGINT is not ignored (a background job);
    the previous handler is restored on exit."""

    def __init__(self) -> None:
        self.requested = False
        self._installed = False
        self._previous: Any = None

    def __enter__(self) -> StopRequest:
        main = threading.current_thread() is threading.main_thread()
        # a background job starts with SIGINT ignored: it stays so
        if main and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:  # the previous handler may be None (set outside Python)
            signal.signal(signal.SIGINT,
                          signal.SIG_DFL if self._previous is None else self._previous)  # fmt: skip
            self._installed = False

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested:  # the second Ctrl-C: now
            raise KeyboardInterrupt
        self.requested = True
