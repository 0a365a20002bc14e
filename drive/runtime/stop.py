"""The stop a signal asks for: a safe stop once drives are being run, at once before.

Signal handlers run in the main thread between bytecodes, and a handler that raises
abandons whatever the main thread was blocked in (a read from a server that never
answers, an import, a file).  Before :meth:`StopRequest.arm` there is no drive to stop, so
a signal ends loading there and then; afterwards it only sets the event, and the loop
ends with its safe stop.
"""

from __future__ import annotations

import signal
import threading
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


class Interrupted(BaseException):
    """A signal came before any drive was commanded.

    Not a :class:`~drive.errors.DriveError`, for the reason ``KeyboardInterrupt`` is not
    an ``Exception``: libraries catch ``Exception`` broadly (python-can's socketcand client
    retries its connect on any, for 10 s), and a signal must get through them.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        name = signal.Signals(signum).name
        super().__init__(f"stopped by {name} before the run began: no drive was commanded")


class StopRequest(threading.Event):
    """Set by :data:`SIGNALS` once installed; see the module's note for before :meth:`arm`."""

    def __init__(self) -> None:
        super().__init__()
        self.armed = False

    def install(self) -> StopRequest:
        for sig in SIGNALS:
            signal.signal(sig, self._on_signal)
        return self

    def arm(self) -> None:
        """From now on a signal asks for the safe stop instead of ending the process."""
        self.armed = True

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        self.set()
        if not self.armed:
            raise Interrupted(signum)


def arm(stop: threading.Event) -> None:
    """Arm ``stop`` if it is a :class:`StopRequest` (a plain event needs nothing)."""
    if isinstance(stop, StopRequest):
        stop.arm()
