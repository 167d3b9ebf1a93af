"""The dashboard on a real-arm session (the simulated SSC-32 behind a pseudo-terminal and
replayed camera frames): the limits panel before the first move, the target measured by a
click, the tracker seeded by a click, the capture."""

import pytest
from playwright.sync_api import expect

from tests.robot.ssc32_double import SimulatedSSC32
from tests.server.conftest import Service

from .conftest import shot


@pytest.fixture(scope="module")
def rig(tmp_path_factory, frames):
    board = SimulatedSSC32()
    s = Service(
        tmp_path_factory.mktemp("web-lynx"),
        ["--driver", "lynx", "--serial", board.port, "--camera", f"replay:{frames[0]}"],
    )
    yield s, board
    s.close()
    board.close()


def _click(page, u, v):
    box = page.locator("#camera").bounding_box()
    page.mouse.click(box["x"] + u * box["width"] / 640, box["y"] + v * box["height"] / 480)


def test_real_arm_path_in_the_browser(rig, frames, page):
    service, board = rig
    (u, v) = frames[1]
    page.goto(service.url + "/")
    page.select_option("select[name=driver]", "lynx")
    page.click("#create")
    expect(page.locator("#limits-panel")).to_be_visible(timeout=30_000)
    expect(page.locator("#limits-text")).to_contain_text(
        f"SSC-32 on {board.port} at 9600 baud", timeout=30_000
    )
    expect(page.locator("#limits-text")).to_contain_text("0.75-2.25 ms, at most 0.3 ms")
    expect(page.locator("#capture")).to_be_disabled()
    expect(page.locator("#reason")).to_contain_text("confirm the workspace limits")
    shot(page, "lynx-1-limits")
    page.click("#confirm-limits")
    expect(page.locator("#limits-panel")).to_be_hidden(timeout=60_000)
    assert any(line.startswith(b"#0P") for line in board.log)  # it moved only now

    page.wait_for_function("document.getElementById('camera').naturalWidth > 0", timeout=60_000)
    expect(page.locator("#reason")).to_contain_text("measure the target")
    page.click("#target-mode")
    _click(page, u, v)
    expect(page.locator("#tracker-status")).to_contain_text("target measured", timeout=30_000)
    _click(page, u, v)
    expect(page.locator("#tracker-status")).to_contain_text("tracking", timeout=30_000)
    expect(page.locator("#capture")).to_be_enabled(timeout=30_000)
    page.click("#capture")
    expect(page.locator("#random")).to_be_enabled(timeout=60_000)
    shot(page, "lynx-2-captured")

    # a trial on the real arm: its event has no distance, and the live view still shows it
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.click("#random")
    expect(page.locator("#log")).to_contain_text("trial 0 (random): tracked only", timeout=120_000)
    expect(page.locator("#trials tbody tr")).to_have_count(1, timeout=30_000)
    assert not errors, errors
