"""The executor on both backends: results stored by the command's process as they come, a
worker killed mid-job run again, a job that keeps dying or raises reported, never dropped."""

import pytest

from server.experiments.executor import Backend, Job, ResultStore, execute

JOBS = "tests.experiments.jobs:"


def _jobs(tmp_path):
    return [
        Job("echo-1", JOBS + "echo", {"x": 1}),
        Job("echo-2", JOBS + "echo", {"x": 2}),
        Job("dies-once", JOBS + "die_once", {"marker": str(tmp_path / "marker")}),
        Job("always-dies", JOBS + "die"),
        Job("raises", JOBS + "fail"),
    ]


def _check(out, store, tmp_path):
    assert sorted(out.done) == ["dies-once", "echo-1", "echo-2"]
    assert set(out.failed) == {"always-dies", "raises"}
    assert "a job that raises" in out.failed["raises"]
    assert store.load("echo-2")["x"] == 2
    assert store.load("dies-once")["survived"] is True
    assert (tmp_path / "marker").exists()  # it did die once
    assert store.failures() == out.failed  # failed.json says so too
    assert not store.has("always-dies") and not store.has("raises")


def test_local_pool(tmp_path):
    store = ResultStore(tmp_path / "runs")
    out = execute(_jobs(tmp_path), store, Backend(processes=2, retries=1))
    _check(out, store, tmp_path)
    pids = {store.load(n)["pid"] for n in ("echo-1", "echo-2")}
    assert len(pids) == 2  # a fresh process per job
    again = execute(_jobs(tmp_path), store, Backend(processes=2, retries=0))
    assert sorted(again.skipped) == ["dies-once", "echo-1", "echo-2"] and not again.done


def test_jobs_get_the_compile_cache_without_importing_jax(tmp_path, monkeypatch):
    """A job's process has jax's compile cache (the values of
    ``learner.enable_compilation_cache``) once it imports jax, and a job that never does is not
    made to import it."""
    monkeypatch.delenv("PILCO_JAX_CACHE", raising=False)  # the suite's: inherited otherwise
    cache = tmp_path / "jax-cache"
    store = ResultStore(tmp_path / "runs")
    jobs = [Job("echo", JOBS + "echo", {"x": 1}), Job("flags", JOBS + "jax_flags")]
    out = execute(jobs, store, Backend(processes=2), env={"PILCO_JAX_CACHE": str(cache)})
    assert sorted(out.done) == ["echo", "flags"]
    flags = store.load("flags")
    assert not flags["jax_before"] and flags["cache_dir"] == str(cache) and cache.is_dir()
    assert (flags["min_compile_s"], flags["min_bytes"]) == (0.5, 0)
    assert not store.load("echo")["jax"]


@pytest.mark.slow
def test_ray(tmp_path):
    import ray  # noqa: F401  (the dev extra has it: a missing Ray fails, never skips)

    store = ResultStore(tmp_path / "runs")
    out = execute(_jobs(tmp_path), store, Backend(processes=2, ray="local", retries=1))
    _check(out, store, tmp_path)
    assert "WorkerCrashedError" in out.failed["always-dies"]


def test_jobs_die_with_the_command(tmp_path):
    """A command killed from outside (SIGKILL: no cleanup runs) takes its running jobs with it:
    they would otherwise go on using the cores, and write into a folder nobody reads."""
    import os
    import signal
    import subprocess
    import sys
    import time

    marker = tmp_path / "pid"
    script = (
        "from server.experiments.executor import Backend, Job, ResultStore, execute\n"
        f"execute([Job('linger', 'tests.experiments.jobs:linger', {{'marker': {str(marker)!r}}})],"
        f" ResultStore({str(tmp_path / 'runs')!r}), Backend(processes=1))\n"
    )
    command = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.monotonic() + 60
    while not marker.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    job = int(marker.read_text())
    os.kill(command.pid, signal.SIGKILL)
    command.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(job, 0)
        except ProcessLookupError:
            break
        with open(f"/proc/{job}/stat") as f:  # a zombie until init reaps it is gone too
            if f.read().split(") ")[1].startswith("Z"):
                break
        time.sleep(0.1)
    else:
        os.kill(job, signal.SIGKILL)
        raise AssertionError("the job outlived its command")
