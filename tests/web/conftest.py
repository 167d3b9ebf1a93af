"""The browser for the dashboard tests: Debian's Chromium through Playwright (never skipped:
`make test` installs it). Screenshots go to data/test-output/web/."""

import shutil
from pathlib import Path

import pytest
from playwright.sync_api import sync_playwright

from tests.server.conftest import REPO

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SHOTS = REPO / "data" / "test-output" / "web"


@pytest.fixture(scope="module")
def page():
    assert CHROMIUM, "Debian's chromium is missing: `make test` installs it (apt-get)"
    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"],
        )
        pg = browser.new_page(viewport={"width": 1280, "height": 800})
        pg.console_lines = []
        pg.on("console", lambda m: pg.console_lines.append(m.text))
        yield pg
        browser.close()


def shot(page, name: str) -> Path:
    path = SHOTS / f"{name}.png"
    page.screenshot(path=path, full_page=True)
    return path


@pytest.hookimpl(tryfirst=True)  # before `-m` selects
def pytest_collection_modifyitems(items):
    for item in items:
        if "tests/web/" in str(item.path):
            item.add_marker(pytest.mark.browser)
