"""Jobs for the executor's tests, importable in a fresh worker process."""

import os
import signal
from pathlib import Path


def echo(x: int) -> dict:
    import sys

    return {"x": x, "pid": os.getpid(), "jax": "jax" in sys.modules}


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


def jax_flags() -> dict:
    """Whether jax was imported before the job's code, and its compile cache flags after."""
    import sys

    before = "jax" in sys.modules
    import jax

    return {
        "jax_before": before,
        "cache_dir": jax.config.jax_compilation_cache_dir,
        "min_compile_s": float(jax.config.jax_persistent_cache_min_compile_time_secs),
        "min_bytes": int(jax.config.jax_persistent_cache_min_entry_size_bytes),
    }
