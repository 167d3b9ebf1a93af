"""The Lynxmotion SSC-32 / SSC-32U serial protocol: the command bytes the driver sends (the
board's double for the tests is tests/robot/ssc32_double.py).

Protocol (SSC-32U manual): ASCII commands ended by CR (a bare LF never executes). A group move
``#<ch>P<pw>[S<speed>] ... T<ms>`` starts and ends every listed servo together (T <= 65535 ms).
``Q`` answers one byte, ``.`` when the move is done and ``+`` while it runs. ``QP <ch>`` answers
one raw byte per channel, the pulse width / 10. ``VER`` answers the version string and CR.
``STOP <ch>`` halts a servo where it is. ``#<ch>PO<offset>`` sets a centre offset (+-100 us).
Moves and bad commands get no answer. The board is open loop: until a channel has been
commanded once its position is unknown, and that first move ignores S and T (full speed).
"""

from __future__ import annotations

from collections.abc import Sequence

VERSION = b"SSC32-V2.50USB"
MAX_T_MS = 65535


def group_move(pulses_us: dict[int, int], duration_ms: int) -> bytes:
    """``#0P1500 #1P1500 ... T500\\r`` for channel -> pulse width (us)."""
    parts = " ".join(f"#{ch}P{pw}" for ch, pw in sorted(pulses_us.items()))
    return f"{parts} T{max(0, min(int(duration_ms), MAX_T_MS))}\r".encode()


def query_pulses(channels: Sequence[int]) -> bytes:
    return ("".join(f"QP {ch} " for ch in channels).strip() + "\r").encode()


def stop(channels: Sequence[int]) -> bytes:
    return "".join(f"STOP {ch}\r" for ch in channels).encode()
