"""``pilco-lab bench view``: what the dashboard with its 3-D view costs the browser without a GPU,
as in the browser tests (Debian's Chromium through Playwright, SwiftShader's software WebGL).

A fresh service (``bench/service.serve``) gets one B2 session with its random trial and one
policy trial. Then the dashboard is loaded three times, and Chromium's processes' CPU time
is taken over the 20 s after each load (``/proc``; the processes descending from this one).
At rest, 30 s after a load, it counts the 3-D view's animation frames that drew (WebGL draw
calls wrapped by an init script) and Chromium's share of a core over 5 s. viser draws on
demand, a frame at least every second; what a frame costs is the lights' and the scene's
(docs/benchmarks.md, the 3-D view's lights). Linux only.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from .service import _wait, children, cpu_seconds, serve

#: counts the frames with draw calls in every frame of the page (the 3-D view's iframe too)
COUNT_DRAWS = """
window.__frames = 0; window.__drawing = 0; let last = -1;
for (const C of [WebGLRenderingContext, WebGL2RenderingContext]) {
  for (const f of ['drawElements', 'drawArrays', 'drawElementsInstanced', 'drawArraysInstanced']) {
    const o = C.prototype[f]; if (!o) continue;
    C.prototype[f] = function (...a) {
      if (last !== window.__frames) { window.__drawing++; last = window.__frames; }
      return o.apply(this, a);
    };
  }
}
const raf = window.requestAnimationFrame.bind(window);
(function tick() { window.__frames++; raf(tick); })();
"""


def _descendants(pid: int) -> list[int]:
    try:
        kids = children(pid)
    except OSError:  # it has ended
        return []
    return kids + [d for k in kids for d in _descendants(k)]


def _chromium_cpu() -> float:
    """CPU seconds (user + system) of the Chromium processes below this process."""
    total = 0.0
    for pid in _descendants(os.getpid()):
        try:
            if b"chrom" in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0]:
                total += cpu_seconds(pid)
        except OSError:
            continue
    return total


def _session(client) -> int:
    sid = client.post("/api/sessions", json={"task": {"block": "B2", "setup": 1}, "seed": 0})
    sid = sid.json()["id"]
    pixel = client.get(f"/api/sessions/{sid}/tracker/suggest").json()
    client.post(f"/api/sessions/{sid}/tracker/seed", json=pixel)
    client.post(f"/api/sessions/{sid}/capture", json={})
    for body in ({"kind": "random_trial"}, {"kind": "learn", "iterations": 1}):
        job = client.post(f"/api/sessions/{sid}/jobs", json=body).json()
        if _wait(client, job["id"])["status"] != "done":
            raise RuntimeError(f"the bench's {body['kind']} job failed")
    return sid


def measure(data: Path, loads: int = 3, after_load: float = 20.0) -> dict:
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        raise RuntimeError("Debian's chromium is missing (make test-deps installs it)")
    proc, client = serve(data)
    try:
        _session(client)
        url = str(client.base_url)
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=chromium,
                args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"],
            )
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.context.add_init_script(COUNT_DRAWS)
            per_load = []
            for _ in range(loads):
                before = _chromium_cpu()
                page.goto(url)
                time.sleep(after_load)
                per_load.append(_chromium_cpu() - before)
            time.sleep(10)  # at rest: 30 s after the last load
            view = next(f for f in page.frames if f != page.main_frame)
            counts = "[window.__frames, window.__drawing]"
            a, before = view.evaluate(counts), _chromium_cpu()
            time.sleep(5)
            z, after = view.evaluate(counts), _chromium_cpu()
            browser.close()
    finally:
        proc.terminate()
        proc.wait(10)
    return {
        "cpu_s_after_load": per_load,
        "after_load_s": after_load,
        "rest_frames_5s": z[0] - a[0],
        "rest_frames_drawing_5s": z[1] - a[1],
        "rest_cpu_share": (after - before) / 5,
    }


def run(out: Path) -> dict:
    with tempfile.TemporaryDirectory(prefix="pilco-bench-view-") as tmp:
        result = measure(Path(tmp))
    loads = ", ".join(f"{s:.1f}" for s in result["cpu_s_after_load"])
    rows = [
        (f"Chromium's CPU s in the {result['after_load_s']:.0f} s after a dashboard load", loads),
        (
            "the 3-D view at rest: animation frames / frames that drew, in 5 s",
            f"{result['rest_frames_5s']} / {result['rest_frames_drawing_5s']}",
        ),
        ("Chromium at rest, share of one core", f"{result['rest_cpu_share']:.0%}"),
    ]
    text = "\n".join(["| what | value |", "|---|---|", *[f"| {a} | {b} |" for a, b in rows]])
    text += "\n\n(software WebGL: SwiftShader, as in the browser tests; a B2 session, two trials)"
    out.mkdir(parents=True, exist_ok=True)
    (out / "view.json").write_text(json.dumps(result, indent=2))
    (out / "view.md").write_text(text + "\n")
    print(text)
    print(f"written to {out / 'view.json'} and {out / 'view.md'}")
    return result
