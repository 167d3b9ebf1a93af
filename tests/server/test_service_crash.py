"""Crashes of the service itself, with real processes and signals: uvicorn SIGKILLed alone (the
OOM killer's way) leaves a worker that must hold the arm, keep the cut trial, mark its job
interrupted and exit, so that resume continues after a restart; WebSockets whose client
vanished are closed, and SIGINT stops a service with sockets open within 5 s."""

import os
import signal
import socket
import sqlite3
import struct
import threading
import time

import httpx
import pytest

from .conftest import Service

pytestmark = pytest.mark.slow  # a service, a learning run or a fuzz campaign


def gone(pid: int) -> bool:
    """Exited: reaped, or a zombie whose threads have all ended (the leader of a process
    with threads shows Z before the others are gone, and its parent cannot reap it yet)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return "State:\tZ" in f.read() and len(os.listdir(f"/proc/{pid}/task")) <= 1
    except FileNotFoundError:
        return True


def wait_gone(pid: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if gone(pid):
            return True
        time.sleep(0.05)
    return False


def rows(db, sql):
    with sqlite3.connect(db) as conn:
        return conn.execute(sql).fetchall()


def kill_uvicorn_while_learning(s: Service, seed: int, iterations: int, when) -> tuple:
    """A random trial, then a learn job; SIGKILL uvicorn alone (the worker is its child and
    survives it) when the job's progress satisfies ``when``; the orphaned worker must exit."""
    try:
        c = s.client
        sid = s.ready_session(seed=seed)
        first = c.post(f"/api/sessions/{sid}/jobs", json={"kind": "random_trial"}).json()
        assert s.wait_job(first["id"])["status"] == "done"
        job = c.post(
            f"/api/sessions/{sid}/jobs", json={"kind": "learn", "iterations": iterations}
        ).json()
        s.wait_progress(job["id"], when)
        pid = c.get(f"/api/sessions/{sid}").json()["worker_pid"]
        s.proc.kill()
        s.proc.wait()
        assert wait_gone(pid, 30), "the orphaned worker did not exit"
    finally:
        s.close()
    return sid, job


def test_uvicorn_killed_alone_mid_trial_keeps_the_trial_and_resumes(tmp_path):
    s = Service(tmp_path)
    sid, job = kill_uvicorn_while_learning(
        s,
        3,
        3,
        lambda p: p.get("iteration") == 1 and p.get("phase") == "trial" and p.get("step", 0) >= 2,
    )
    status, error = rows(s.db, f"SELECT status, error FROM jobs WHERE id = {job['id']}")[0]
    assert status == "interrupted" and "service" in error
    trials = rows(
        s.db, f'SELECT "index", complete FROM trials WHERE session_id = {sid} ORDER BY "index"'
    )
    assert trials == [(0, 1), (1, 1), (2, 0)]  # the cut trial is kept, as incomplete
    assert rows(s.db, "PRAGMA integrity_check") == [("ok",)]

    again = Service(tmp_path)  # the same database
    try:
        r = again.client.post(f"/api/sessions/{sid}/resume")
        assert r.status_code == 201, r.text
        assert r.json()["params"]["iterations"] == 1
        assert again.wait_job(r.json()["id"])["status"] == "done"
        assert len(again.client.get(f"/api/sessions/{sid}/trials").json()) == 4
    finally:
        again.close()


def test_uvicorn_killed_alone_in_the_policy_search_interrupts_the_job(tmp_path):
    s = Service(tmp_path)
    sid, job = kill_uvicorn_while_learning(
        s, 4, 2, lambda p: p.get("optimisation_iteration", 0) >= 2
    )
    assert rows(s.db, f"SELECT status FROM jobs WHERE id = {job['id']}") == [("interrupted",)]
    assert len(rows(s.db, f"SELECT id FROM trials WHERE session_id = {sid}")) == 1


def test_uvicorn_killed_alone_mid_jog_cuts_the_jog(tmp_path):
    """The worker of a dead service latches the arm's e-stop: an 8 s jog in flight ends at its
    next ramp step, and the worker exits at once instead of ramping on to the goal."""
    s = Service(tmp_path)
    try:
        c = s.client
        sid = c.post("/api/sessions", json={"realtime": True}).json()["id"]
        c.post(
            f"/api/sessions/{sid}/tracker/seed",
            json=c.get(f"/api/sessions/{sid}/tracker/suggest").json(),
        )
        assert c.post(f"/api/sessions/{sid}/capture", json={}).status_code == 200
        pid = c.get(f"/api/sessions/{sid}").json()["worker_pid"]
        jog = threading.Thread(
            target=lambda: httpx.post(
                f"{s.url}/api/sessions/{sid}/arm/move",
                json={"pulses": [1.2, 1.8, 1.2, 1.6], "duration": 8},
                timeout=30,
            )
        )
        jog.start()
        time.sleep(1.0)
        s.proc.kill()
        s.proc.wait()
        t0 = time.monotonic()
        assert wait_gone(pid, 30)
        assert time.monotonic() - t0 < 3.0, "the jog ran on after the service died"
        jog.join(30)
    finally:
        s.close()


def _abort(sock: socket.socket) -> None:
    """Close with RST, as a client that crashed or lost its network."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


def _open_ws(port: int, sid: int) -> socket.socket:
    sock = socket.create_connection(("127.0.0.1", port), timeout=10)
    sock.sendall(
        (
            f"GET /api/sessions/{sid}/ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
            "Upgrade: websocket\r\nConnection: Upgrade\r\n"
            "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    assert b" 101 " in sock.recv(4096).split(b"\r\n")[0]
    return sock


def test_vanished_websockets_are_closed_and_sigint_stops_within_5_s(tmp_path):
    s = Service(tmp_path)
    try:
        sid = s.client.post("/api/sessions", json={}).json()["id"]
        socks = [_open_ws(s.port, sid) for _ in range(20)]
        deadline = time.monotonic() + 10
        while s.client.get("/api/health").json()["live_sockets"] < 20:
            assert time.monotonic() < deadline
            time.sleep(0.1)
        for sock in socks[:15]:
            _abort(sock)
        deadline = time.monotonic() + 10
        while s.client.get("/api/health").json()["live_sockets"] > 5:
            assert time.monotonic() < deadline, "vanished sockets are still served"
            time.sleep(0.1)
        t0 = time.monotonic()
        os.kill(s.proc.pid, signal.SIGINT)  # five sockets still open
        s.proc.wait(10)
        assert time.monotonic() - t0 < 5.0
        for sock in socks[15:]:
            sock.close()
    finally:
        s.close()
