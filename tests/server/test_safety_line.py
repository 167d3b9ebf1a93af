"""The safety line survives the worker's death at any instant: a process SIGKILLed while it
reads or writes the flags leaves them usable by the web process and by the next worker (a
``multiprocessing.Event`` deadlocked here in about a third of the kills: its semaphore stayed
taken by the dead reader). A worker that does not answer its start is killed, not left
holding the arm, and one that dies halfway through a reply is gone (503), not an error."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time

import pytest

from server import manager
from server.safety import SafetyLine

KILLS = 20
OPS = ("set", "clear", "is_set")


def _hammer(line: SafetyLine, ready) -> None:
    """A worker's use of the line, without pause: the watchdog's reads, ``held`` set and
    cleared."""
    ready.set()
    while True:
        if not line.estop.is_set():
            line.held.set()
        line.stop.is_set()
        line.held.clear()


def _returns(call, timeout: float = 2.0) -> bool:
    t = threading.Thread(target=call, daemon=True)
    t.start()
    t.join(timeout)
    return not t.is_alive()


def test_a_worker_killed_mid_read_leaves_the_line_usable():
    ctx = mp.get_context("spawn")
    line = SafetyLine.new()
    for k in range(KILLS):
        ready = ctx.Event()  # the test's own handshake, never touched after the kill
        p = ctx.Process(target=_hammer, args=(line, ready), daemon=True)
        p.start()
        assert ready.wait(60)
        time.sleep(0.02 + 0.003 * k)
        os.kill(p.pid, signal.SIGKILL)
        p.join()
        locked = [  # names only: a locked Event's repr would wait for its lock too
            name
            for name in ("estop", "held", "stop")
            if not all(_returns(getattr(getattr(line, name), op)) for op in OPS)
        ]
        assert locked == [], f"kill {k} of {KILLS}"


def _set_later(flag, delay: float) -> None:
    time.sleep(delay)
    flag.set()


def test_a_flag_set_in_another_process_is_seen_and_waited_for():
    line = SafetyLine.new(estopped=True)
    assert line.estop.is_set() and not line.held.is_set() and not line.stop.is_set()
    t0 = time.monotonic()
    assert not line.held.wait(0.05)
    assert time.monotonic() - t0 >= 0.05
    p = mp.get_context("spawn").Process(target=_set_later, args=(line.held, 0.2), daemon=True)
    p.start()
    assert line.wait_held(30) is not None
    p.join()
    line.held.clear()
    assert not line.held.is_set()


def test_a_worker_that_does_not_answer_its_start_is_killed(tmp_path, monkeypatch):
    monkeypatch.setattr(manager, "START_TIMEOUT", 0.01)  # it is still importing by then
    before = {c.pid for c in mp.active_children()}
    with pytest.raises(manager.WorkerGone, match="did not answer"):
        manager.WorkerHandle(1, str(tmp_path / "x.db"), str(tmp_path), SafetyLine.new())
    started = [c for c in mp.active_children() if c.pid not in before]
    assert started == []  # active_children() also reaps: a live one would be listed


def _dies_mid_reply(session_id, db_path, data_dir, conn, line) -> None:
    """A worker that answers its start, then dies halfway through its first reply (the
    header says 1000 bytes, 10 come)."""
    from server.transport import Reply

    conn.send((0, Reply(True, {"ready": True})))
    conn.recv()
    os.write(conn.fileno(), (1000).to_bytes(4, "big", signed=True) + b"x" * 10)
    os._exit(1)


def test_a_worker_that_dies_mid_reply_is_gone_not_an_error(tmp_path, monkeypatch):
    monkeypatch.setattr(manager, "_worker_main", _dies_mid_reply)
    h = manager.WorkerHandle(1, str(tmp_path / "x.db"), str(tmp_path), SafetyLine.new())
    with pytest.raises(manager.WorkerGone):
        h.request("frame", timeout=30)
    h.join(5)
    assert not h.alive
