"""The design page in Chromium: slider-to-plot latency on the seed rig (issue 11).

Starts a live server (uvicorn, temporary SQLite), stores the seed rig, opens
``/ui/rigs/{id}/design`` in Debian's Chromium (headless) and moves the K_D slider with
the keyboard (ArrowRight / ArrowLeft, ``MOVES`` times). Each latency runs from the
keydown event's timestamp to the animation frame after every plot and readout has been
redrawn (the page records it in ``window.__latencies``), so it is what a user sees after
the first load. The first load (the sweep computed once and cached as an analysis, then
read from the store) is reported too. No python-control counterpart.
"""

from __future__ import annotations

import atexit
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from benchmarks import Case

MOVES = 120


def cases() -> Iterator[Case]:
    import httpx
    from playwright.sync_api import sync_playwright

    from tests.ui.live import CHROMIUM, CHROMIUM_ARGS, chromium_available, live_server

    if not chromium_available():
        print(f"  ui: Chromium is not installed at {CHROMIUM} (apt-get install chromium); skipped", file=sys.stderr)
        return
    stack = ExitStack()
    atexit.register(stack.close)
    tmp = Path(tempfile.mkdtemp(prefix="hilstab-bench-ui-"))
    stack.callback(shutil.rmtree, tmp, True)
    base = stack.enter_context(live_server(tmp))
    rig_id = httpx.post(f"{base}/api/v1/rigs", json={"preset": "seed-rig"}, timeout=60).json()["id"]
    pw = stack.enter_context(sync_playwright())
    browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
    stack.callback(browser.close)
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    loads = []
    for _ in range(2):  # computed, then read from the store
        t0 = time.perf_counter()
        page.goto(f"{base}/ui/rigs/{rig_id}/design")
        page.wait_for_selector("body[data-ready='1']", timeout=120_000)
        loads.append(time.perf_counter() - t0)
    page.focus("#kd-slider")
    n = int(page.evaluate("window.hilstabDesign.sweep.kd_Ns_per_m.length"))

    def move(key: str) -> None:
        done = int(page.evaluate("window.__latencies.length"))
        page.keyboard.press(key)
        page.wait_for_function(f"window.__latencies.length > {done}")

    page.keyboard.press("Home")
    page.wait_for_function("document.body.dataset.kdIndex === '0'")
    page.evaluate("window.__latencies.length = 0")
    for k in range(MOVES):
        move("ArrowRight" if (k // (n - 1)) % 2 == 0 else "ArrowLeft")
    lat = np.array(page.evaluate("window.__latencies"), dtype=float)
    p50, p95 = np.percentile(lat, [50, 95])
    print(f"  ui: slider-to-plot latency over {lat.size} keyboard moves: p50 {p50:.1f} ms, p95 {p95:.1f} ms, "
          f"max {lat.max():.1f} ms (goal p95 < 150 ms); first load {loads[0]:.2f} s (sweep computed), "
          f"{loads[1]:.2f} s (read from the store)", file=sys.stderr)
    def reload() -> None:
        page.goto(f"{base}/ui/rigs/{rig_id}/design")
        page.wait_for_selector("body[data-ready='1']", timeout=120_000)

    yield Case(f"design page load, sweep read from the store ({n} K_D; first load {loads[0]:.1f} s computed it)",
               reload, repeat=3)
    reload()
    page.focus("#kd-slider")
    yield Case(f"slider->plot p50 {p50:.1f} ms, p95 {p95:.1f} ms ({lat.size} moves; row: one move incl. Playwright)",
               lambda: move("ArrowLeft"), repeat=20)
