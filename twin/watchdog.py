"""A watchdog that stops the arm when setpoints stop arriving.

Baxter holds its last position by itself when joint commands stop for longer than its command
timeout (0.2 s).  This watchdog is the twin's own, shorter line: the streaming loop ``feed``s it
after every setpoint; if no setpoint arrives within ``timeout`` seconds (the loop stalled, the
process hung in a callback, a planner blocked the thread), a background thread calls
``on_timeout`` once, which stops the arm, and the streaming loop refuses to send anything more.

The clock is injectable (``time.monotonic`` by default) so tests run on simulated time.
"""
from __future__ import annotations

import threading
import time
from typing import Callable


class Watchdog:
    """Calls ``on_timeout(elapsed_s)`` once if ``feed`` is not called for ``timeout`` seconds.

    Args:
        timeout: s without a feed after which the watchdog trips.
        on_timeout: called once, with the seconds since the last feed, from the watchdog
            thread (or from ``check``); it must be safe to call from another thread.
        clock: monotonic time source (s).
        poll: s between checks of the background thread (default ``timeout / 4``).
        threaded: run the background thread; with ``False`` only explicit ``check`` calls
            (and the streaming loop's own checks) can trip it.

    Use ``with watchdog.lock:`` around "check ``tripped``, send, ``feed``" so that a trip can
    never fall between the check and the send.
    """

    def __init__(self, timeout: float, on_timeout: Callable[[float], None],
                 clock: Callable[[], float] = time.monotonic, poll: float | None = None,
                 threaded: bool = True):
        if not timeout > 0:
            raise ValueError(f"watchdog timeout must be positive, got {timeout}")
        self.timeout = float(timeout)
        self.on_timeout = on_timeout
        self.clock = clock
        self.poll = float(poll) if poll is not None else self.timeout / 4
        self.threaded = threaded
        self.lock = threading.RLock()
        self.tripped = False
        self.elapsed = 0.0              # s since the last feed when it tripped
        self._last = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "Watchdog":
        """Arm the watchdog: the timeout counts from now."""
        self._last = self.clock()
        self._stop.clear()
        if self.threaded and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="twin-watchdog", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Disarm (the streaming loop finished); joins the background thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=max(1.0, 4 * self.poll))
            self._thread = None
        self._last = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ------------------------------------------------------------------ use
    def feed(self) -> None:
        """A setpoint was sent: restart the timeout."""
        self._last = self.clock()

    def check(self) -> bool:
        """Trip if the timeout has passed since the last feed; return ``tripped``."""
        last = self._last
        if not self.tripped and last is not None:
            elapsed = self.clock() - last
            if elapsed > self.timeout:
                self._trip(elapsed)
        return self.tripped

    def _trip(self, elapsed: float) -> None:
        # The lock keeps the trip out of a "check, send, feed" section; if that section is
        # itself hung (holding the lock), stop the arm anyway rather than wait for it.
        got = self.lock.acquire(timeout=self.timeout)
        try:
            if self.tripped:
                return
            self.tripped = True
            self.elapsed = float(elapsed)
        finally:
            if got:
                self.lock.release()
        self.on_timeout(self.elapsed)

    def _run(self) -> None:
        while not self._stop.wait(self.poll):
            if self.check():
                return
