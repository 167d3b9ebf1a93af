"""Jobs for the executor's tests, importable in a fresh worker process."""

import os
import signal
from pathlib import Path


def echo(x: int) -> dict:
    return {"x": x, "pid": os.getpid()}


def die_once(marker: str) -> dict:
    """Killed (SIGKILL, as the OOM killer does) the first time, fine the second."""
    path = Path(marker)
    if not path.exists():
        path.write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return {"survived": True, "pid": os.getpid()}


def die() -> dict:
    os.kill(os.getpid(), signal.SIGKILL)
    return {}


def fail() -> dict:
    raise ValueError("a job that raises")


def linger(marker: str) -> dict:
    """Write this process's pid, then stay for a minute."""
    import time

    Path(marker).write_text(str(os.getpid()))
    time.sleep(60)
    return {}
