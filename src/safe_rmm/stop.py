"""Stop a long job at a safe point on SIGINT or SIGTERM instead of in the middle of a step.

Inside ``with StopSignals() as stop:`` the first SIGINT or SIGTERM only sets ``stop.signum``
(and says so on stderr) and calls ``on_signal(signum)`` if given (e.g. to pass the signal on to
worker processes); the job checks it between steps, writes what it has and stops. A second
signal raises ``KeyboardInterrupt`` at once. Outside the main thread (where Python cannot install
handlers) it does nothing.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """Context manager catching SIGINT/SIGTERM into :attr:`signum` (0 while none came)."""

    def __init__(
        self,
        what: str = "stopping at the next safe point",
        on_signal: Callable[[int], None] | None = None,
    ) -> None:
        self.what, self.signum, self.on_signal = what, 0, on_signal
        self._old: dict = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handle) for s in SIGNALS}
        return self

    def _handle(self, signum: int, frame) -> None:
        if self.signum:
            raise KeyboardInterrupt
        self.signum = signum
        print(
            f"\n{signal.Signals(signum).name}: {self.what} (send it again to stop at once)",
            file=sys.stderr,
            flush=True,
        )
        if self.on_signal is not None:
            self.on_signal(signum)

    def __exit__(self, *exc) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old = {}
