"""SIGINT and SIGTERM for sim_node, without exceptions through user callbacks (no rclpy here).

Imported by the entry point before anything heavy, so that a signal during the imports, the
kernel compilation or the node's construction ends the process cleanly too.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import signal


class ShutdownRequest(BaseException):
    """A signal arrived before the node spins (kernels compiling, node starting).

    A BaseException, so that no ``except Exception`` on the way can swallow it.
    """


class SignalGate:
    """SIGINT and SIGTERM, handled without exceptions through user callbacks.

    A new gate only records signals: the imports of C extensions (numpy, rclpy) turn any
    exception raised inside them into an ImportError, so nothing may be raised there.
    :meth:`arm` (the node's construction: rclpy.init, kernel compilation) makes a signal raise
    :class:`ShutdownRequest`, which nothing in that path catches, so a slow start ends at once.
    :meth:`open` (spinning) records again: callbacks (a recorder split, a parameter change) run
    to their end, and :func:`spin_until_signal` returns at its next wake-up.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._raising = False
        self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}

    def _handle(self, signum: int, frame: object) -> None:
        self.signum = signum
        if self._raising:
            raise ShutdownRequest(signum)

    def arm(self) -> None:
        """From now on a signal raises ShutdownRequest (raises now if one came already)."""
        self._raising = True
        if self.signum is not None:
            raise ShutdownRequest(self.signum)

    def open(self) -> None:
        """From now on a signal is recorded, not raised (raises now if one came already)."""
        self.hold()
        if self.signum is not None:
            raise ShutdownRequest(self.signum)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Record, not raise, inside; raise on leaving if a signal came (and the gate was armed).

        For native code that calls back into Python (numba loading or compiling kernels through
        llvmlite's ctypes callbacks): an exception raised in such a callback is printed and
        dropped by ctypes, so the signal is acted on when the native call returns instead.
        """
        was = self._raising
        self._raising = False
        try:
            yield
        finally:
            self._raising = was
        if was and self.signum is not None:
            raise ShutdownRequest(self.signum)

    def hold(self) -> None:
        """Record signals from now on without raising (for the clean-up: it runs to its end)."""
        self._raising = False

    @property
    def requested(self) -> bool:
        """Whether SIGINT or SIGTERM has arrived."""
        return self.signum is not None

    def restore(self) -> None:
        """Put the previous handlers back."""
        for s, h in self._previous.items():
            signal.signal(s, h)
