"""The web process stays light: serving the API (sessions, limits, the OpenAPI document, a
worker-free read of every kind) imports neither jax, MuJoCo nor the worker; those live in the
session workers' own interpreters."""

import subprocess
import sys

from .conftest import REPO

SCRIPT = """
import sys, tempfile, pathlib
from fastapi.testclient import TestClient
from server.api.app import create_app
from server.settings import ServiceSettings

app = create_app(ServiceSettings(data=pathlib.Path(tempfile.mkdtemp()), viser_port=0))
c = TestClient(app, base_url="http://127.0.0.1:8000")
sid = c.post("/api/sessions", json={"task": {"block": "B3", "setup": 2}}).json()["id"]
for path in ("/api/sessions", f"/api/sessions/{sid}", f"/api/sessions/{sid}/limits",
             f"/api/sessions/{sid}/trials", f"/api/sessions/{sid}/export", "/openapi.json"):
    assert c.get(path).status_code == 200, path
heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("jax", "jaxlib", "mujoco")
               or m in ("server.worker", "learner"))
print(heavy)
"""


def test_the_web_process_imports_no_jax_mujoco_or_worker():
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
