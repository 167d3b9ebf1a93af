"""The safety line between the web process and a session's worker, beside the request pipe.

The pipe carries quick requests one at a time, and the worker reads it only between control
steps and L-BFGS iterations, so nothing on it can be trusted to stop the arm at once. E-stop
and stop therefore travel on process-shared flags instead (``Flag``: no process ever locks
them, so a worker killed at any instant leaves them usable):

- ``estop`` (set by the web process): the worker's watchdog thread (``Watchdog``) polls it every
  ``POLL`` seconds, whatever the worker's main thread is doing (a ramp, an observe wait, a
  trial, the GP fit, the policy search), and holds the arm: ``Arm.estop`` takes the driver's
  lock, so it waits at most for the one command in flight, and every later command of the
  main thread is refused (``EStopped``).
- ``held`` (set by the worker): the arm is holding after that e-stop; the e-stop route waits
  for it and reports the time.
- ``stop``: end the current trial within one control period (the arm holds its pose).

The watchdog also watches the web process itself: when it is gone (SIGKILL of uvicorn alone,
the OOM killer's way), the worker e-stops the arm (a ramp in flight ends at its next step),
ends the trial so that it is committed as incomplete, marks its job ``interrupted`` and exits
(``Worker``); if its main thread does not get there within ``ORPHAN_GRACE`` seconds (a long
GP fit, with no trial at stake), the watchdog marks the job itself and ends the process.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

POLL = 0.01  # s: how often the watchdog looks at the e-stop event and the parent
ORPHAN_GRACE = 20.0  # s: how long an orphaned worker's main thread has to wind down
WAIT_POLL = 0.001  # s: how often ``Flag.wait`` looks


class Flag:
    """A process-shared boolean that no process ever locks: one byte of shared memory, whose
    load and store are atomic.

    A ``multiprocessing.Event`` takes a semaphore even to be read. A worker killed while its
    watchdog held it (SIGKILL, the OOM killer; the watchdog reads ``estop`` every ``POLL``)
    left it taken for good, and every later read or set, in every process, waited forever: the
    next worker of the session never answered, and the e-stop route would have blocked the
    service's event loop (tests/server/test_safety_line.py kills readers to show it)."""

    def __init__(self) -> None:
        self._byte = mp.get_context("spawn").RawValue(ctypes.c_bool, False)

    def set(self) -> None:
        self._byte.value = True

    def clear(self) -> None:
        self._byte.value = False

    def is_set(self) -> bool:
        return bool(self._byte.value)

    def wait(self, timeout: float) -> bool:
        """True as soon as the flag is set, False after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while not self.is_set():
            if time.monotonic() >= deadline:
                return False
            time.sleep(WAIT_POLL)
        return True


@dataclass
class SafetyLine:
    estop: Flag  # shared memory: picklable into the worker when it is spawned
    held: Flag
    stop: Flag

    @classmethod
    def new(cls, estopped: bool = False) -> SafetyLine:
        line = cls(Flag(), Flag(), Flag())
        if estopped:
            line.estop.set()
        return line

    def wait_held(self, timeout: float) -> float | None:
        """Seconds until the worker reported the arm held, or None after ``timeout``."""
        t0 = time.monotonic()
        return time.monotonic() - t0 if self.held.wait(timeout) else None


class Watchdog(threading.Thread):
    """The worker's thread that acts on the safety line (see the module's docstring).

    ``arm()`` returns the connected arm or None (not opened yet); ``orphaned(reason)`` is
    called once when the web process is gone; ``give_up()`` once, ``ORPHAN_GRACE`` seconds
    later, if the process is still running."""

    def __init__(
        self,
        line: SafetyLine,
        arm: Callable,
        orphaned: Callable[[str], None],
        give_up: Callable[[], None],
    ):
        super().__init__(name="pilco-watchdog", daemon=True)
        self.line, self.arm, self.orphaned, self.give_up = line, arm, orphaned, give_up
        self.parent = mp.parent_process()
        self.orphan_since: float | None = None

    def run(self) -> None:
        while True:
            if self.line.estop.is_set() and not self.line.held.is_set():
                self.hold()
            if self.orphan_since is None and self.parent is not None and not self.parent.is_alive():
                self.orphan_since = time.monotonic()
                self.hold()  # latched: a ramp in flight is cut at its next step
                self.line.stop.set()
                self.orphaned("the service went away while the job ran")
            elif (
                self.orphan_since is not None
                and time.monotonic() - self.orphan_since > ORPHAN_GRACE
            ):
                self.give_up()
                return
            time.sleep(POLL)

    def hold(self) -> None:
        arm = self.arm()
        if arm is None:
            return  # the worker checks the event itself right after it opens the arm
        arm.estop()
        self.line.held.set()
