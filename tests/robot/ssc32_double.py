"""A simulated SSC-32 behind a pseudo-terminal, for the tests: it parses the bytes the driver
sends and answers as the board does (server/robot/ssc32.py has the protocol)."""

from __future__ import annotations

import contextlib
import os
import re
import threading
import time
from dataclasses import dataclass, field

from server.robot.ssc32 import MAX_T_MS, VERSION


@dataclass
class _Servo:
    known: bool = False
    start: float = 1500.0
    target: float = 1500.0
    t0: float = 0.0
    duration: float = 0.0
    offset: int = 0

    def now(self, t: float) -> float:
        if not self.known:
            return 0.0
        if self.duration <= 0 or t >= self.t0 + self.duration:
            return self.target
        return self.start + (self.target - self.start) * (t - self.t0) / self.duration


@dataclass
class SimulatedSSC32:
    """An SSC-32 behind a pseudo-terminal: open ``port`` with pyserial like the real board.

    ``drop`` makes it stop answering (a board that went away); ``garble`` replaces its answers
    with noise (a wrong baud rate). ``log`` keeps every command line received (bytes, with CR).
    """

    channels: int = 32
    drop: bool = False
    garble: bool = False
    log: list[bytes] = field(default_factory=list)
    first_moves: list[int] = field(default_factory=list)  # channels whose first move was instant

    def __post_init__(self):
        self.servos = [_Servo() for _ in range(self.channels)]
        self._master, slave = os.openpty()
        self.port = os.ttyname(slave)
        self._slave = slave
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="ssc32-double")
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(1.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def pulse(self, ch: int) -> float:
        return self.servos[ch].now(time.monotonic())

    # -- the byte stream ---------------------------------------------------------------------
    def _run(self) -> None:
        import select

        buf = b""
        while not self._stop.is_set():
            r, _, _ = select.select([self._master], [], [], 0.05)
            if not r:
                continue
            try:
                chunk = os.read(self._master, 4096)
            except OSError:
                return
            buf += chunk
            while b"\r" in buf:
                line, buf = buf.split(b"\r", 1)
                self.log.append(line + b"\r")
                reply = self._execute(line.decode("ascii", "replace").strip())
                if reply and not self.drop:
                    if self.garble:
                        reply = bytes((b * 7 + 13) % 256 for b in reply)
                    os.write(self._master, reply)

    def _execute(self, line: str) -> bytes:
        now = time.monotonic()
        upper = line.upper()
        if upper == "VER":
            return VERSION + b"\r"
        if upper == "Q":
            moving = any(s.known and now < s.t0 + s.duration for s in self.servos)
            return b"+" if moving else b"."
        if upper.startswith("QP"):
            chans = [int(c) for c in re.findall(r"QP\s*(\d+)", upper)]
            return bytes(
                min(255, int(round(self.servos[c].now(now) / 10)))
                for c in chans
                if c < self.channels
            )
        if upper.startswith("STOP"):
            for c in re.findall(r"STOP\s*(\d+)", upper):
                s = self.servos[int(c)]
                s.start = s.target = s.now(now)
                s.duration = 0.0
            return b""
        m = re.fullmatch(r"((?:#\d+P(?:O-?)?\d+(?:S\d+)?\s*)+)(?:T(\d+))?", upper)
        if not m:
            return b""  # the board ignores what it cannot parse
        duration = min(int(m.group(2) or 0), MAX_T_MS) / 1000.0
        for ch, offset, pw in re.findall(r"#(\d+)P(O?)(-?\d+)", m.group(1)):
            s = self.servos[int(ch)]
            if offset:
                s.offset = max(-100, min(100, int(pw)))
                continue
            pw = max(500, min(2500, int(pw)))
            if not s.known:  # unknown position: the first move goes at full speed
                s.known, s.start, s.target, s.duration = True, pw, pw, 0.0
                self.first_moves.append(int(ch))
            else:
                s.start, s.target, s.t0, s.duration = s.now(now), pw, now, duration
        return b""
