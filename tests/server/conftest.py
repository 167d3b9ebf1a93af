"""A real service: ``pilco-lab serve`` in its own process on a free port, with a real SQLite
file in a temporary directory, driven over HTTP.

Its sessions search with the suite's quick budget (``QUICK``, as ``PILCO_LEARNER__*``): these
tests are of the service's plumbing, and learning quality is tested headless (tests/robot,
tests/learner) with the learner's defaults. ``Service(..., quick=False)`` keeps the defaults."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

REPO = Path(__file__).resolve().parents[2]

#: The policy search's budget in the suite's services, reproductions and sweeps
#: (server.settings.LearnerBudget): 20 L-BFGS iterations and no rescue searches instead of 150
#: and 4, for tests of what is stored, shown and resumed rather than of what is learned.
QUICK = {"policy_maxiter": 20, "stall_restarts": 0}


def free_port() -> int:
    return free_ports(1)[0]


def free_ports(n: int) -> list[int]:
    """``n`` distinct free ports: each socket stays bound until all are chosen, so that the
    system cannot hand the same port out twice (it did: the service's API and its viser port
    were once the same, and the service did not start)."""
    sockets = [socket.socket() for _ in range(n)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


class Service:
    def __init__(self, root: Path, extra_args=(), env=None, quick: bool = True):
        self.root = root
        self.port, self.viser_port = free_ports(2)
        self.db = root / "pilco.db"
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **os.environ,
            "PILCO_DATA": str(root),
            "PILCO_JAX_CACHE": str(REPO / "data" / "jax-cache"),
            **({f"PILCO_LEARNER__{k.upper()}": str(v) for k, v in QUICK.items()} if quick else {}),
            **(env or {}),
        }
        self.log = open(root / "service.log", "w")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "server.cli",
                "serve",
                "--port",
                str(self.port),
                "--db",
                str(self.db),
                "--viser-port",
                str(self.viser_port),
                "--no-warmup",  # tests/server/test_warmup.py and the service bench cover it
                *extra_args,
            ],
            cwd=REPO,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        self.client = httpx.Client(base_url=self.url, timeout=300)
        deadline = time.monotonic() + 60
        while True:
            try:
                if self.client.get("/api/health").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError(
                    "the service did not start: " + (root / "service.log").read_text()
                )
            time.sleep(0.2)

    def wait_job(
        self,
        job_id: int,
        timeout: float = 300,
        until=("done", "failed", "cancelled", "interrupted"),
    ) -> dict:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            job = self.client.get(f"/api/jobs/{job_id}").json()
            if job["status"] in until:
                return job
            time.sleep(0.1)
        raise TimeoutError(f"job {job_id} still {job['status']}")

    def wait_progress(self, job_id: int, ok, timeout: float = 300) -> dict:
        """Poll a queued or running job until ``ok(progress)`` holds."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            job = self.client.get(f"/api/jobs/{job_id}").json()
            if ok(job["progress"]):
                return job
            assert job["status"] in ("queued", "running"), job
            time.sleep(0.02)
        raise TimeoutError(job)

    def ready_session(self, block="B2", setup=1, seed=0, learner=None) -> int:
        """A session with the tracker seeded and start and target captured (``learner``: its
        budgets, instead of the service's)."""
        c = self.client
        body = {"driver": "sim", "task": {"block": block, "setup": setup}, "seed": seed}
        sid = c.post("/api/sessions", json=body | {"learner": learner or {}}).json()["id"]
        pixel = c.get(f"/api/sessions/{sid}/tracker/suggest").json()
        assert c.post(f"/api/sessions/{sid}/tracker/seed", json=pixel).status_code == 200
        assert c.post(f"/api/sessions/{sid}/capture", json={}).status_code == 200
        return sid

    def close(self) -> None:
        self.client.close()
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


@pytest.fixture(scope="module")
def service(tmp_path_factory):
    s = Service(tmp_path_factory.mktemp("service"))
    yield s
    s.close()
