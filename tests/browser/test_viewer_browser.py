"""The run viewer in a real headless browser (``make test-browser``; not part of ``make test``).

A small run folder (tests/viewer_run.py: the procedural room's real mesh, its left half as the
step-5 snapshot) is served on 127.0.0.1 at a free port; headless Chromium (Debian's package,
WebGL through SwiftShader: ``--use-gl=angle --use-angle=swiftshader --enable-unsafe-swiftshader``,
see tests/browser/cdp.py) opens the page. The checks: the page loads without console errors, and
screenshots show the mesh (non-background pixels in the middle of the view) at two slider
positions that differ (step 5: the left half of the room; step 10: the whole room, so its right
side gains mesh pixels), the step set through the server's API as the slider would. Screenshots
go to $NARUTOJAX_SCREENSHOTS (default: the test's tmp folder). Every wait is bounded.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser
viser = pytest.importorskip("viser", reason="the viewer extra: pip install 'narutojax[viewer]'")

from tests.browser.cdp import Browser, find_chromium  # noqa: E402
from tests.viewer_run import SNAPSHOT_STEP, STEPS, write_run  # noqa: E402

SIZE = (1280, 800)
BACKGROUND_DELTA = 40  # a pixel this far (max over channels) from the page's background is drawn


@pytest.fixture(scope="module")
def browser():
    binary = find_chromium()
    if binary is None:
        pytest.fail("no chromium binary: make test-browser installs Debian's chromium package")
    browser = Browser(binary, size=SIZE)
    yield browser
    browser.close()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp("viewer_browser_run"))


@pytest.fixture
def shots(tmp_path):
    folder = Path(os.environ.get("NARUTOJAX_SCREENSHOTS", tmp_path))
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def drawn(image: np.ndarray, box: tuple[float, float, float, float]) -> float:
    """Share of pixels in ``box`` (x0, y0, x1, y1 as fractions of the image) that differ from the
    background (the colour of the view's bottom-left area, left of the control panel)."""
    h, w = image.shape[:2]
    background = np.median(image[int(0.85 * h) : int(0.95 * h), int(0.1 * w) : int(0.25 * w)].reshape(-1, 3), axis=0)
    x0, y0, x1, y1 = (int(round(f * s)) for f, s in zip(box, (w, h, w, h)))
    region = image[y0:y1, x0:x1].astype(np.int32)
    return float(np.mean(np.abs(region - background).max(axis=-1) > BACKGROUND_DELTA))


# the room fills the middle of the view (left of the control panel on the right)
MIDDLE = (0.3, 0.3, 0.68, 0.8)
LEFT = (0.3, 0.3, 0.47, 0.8)
RIGHT = (0.51, 0.3, 0.68, 0.8)


def wait_for(predicate, timeout: float, what: str, browser: Browser):
    """Screenshots every half second until ``predicate(image)`` holds -> that image (bounded)."""
    deadline = time.monotonic() + timeout
    while True:
        image = browser.screenshot()
        if predicate(image):
            return image
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not seen within {timeout} s (middle drawn share {drawn(image, MIDDLE):.3f})")
        time.sleep(0.5)


def test_view_shows_the_mesh_at_two_steps(browser, run_dir, shots):
    from narutojax.viz.viewer import view_run

    viewer = view_run(run_dir, host="127.0.0.1", port=0, step=SNAPSHOT_STEP, block=False)
    try:
        viewer.show["uncertainty"].value = False  # the mesh alone is measured
        viewer.set_step(SNAPSHOT_STEP)
        browser.goto(viewer.url)
        assert browser.evaluate("document.title") is not None
        half = wait_for(lambda im: drawn(im, LEFT) > 0.15, 90, "the step-5 mesh", browser)
        time.sleep(1.0)
        half = browser.screenshot(shots / "viewer_step05.png")
        assert drawn(half, LEFT) > 0.15, "the left half of the room is drawn at step 5"
        viewer.set_step(STEPS)  # as moving the slider does: the page updates over its websocket
        right_before = drawn(half, RIGHT)
        full = wait_for(lambda im: drawn(im, RIGHT) > right_before + 0.1, 60, "the step-10 mesh", browser)
        time.sleep(1.0)
        full = browser.screenshot(shots / "viewer_step10.png")
        assert drawn(full, LEFT) > 0.15 and drawn(full, RIGHT) > right_before + 0.1
        changed = np.mean(np.abs(full.astype(int) - half.astype(int)).max(axis=-1) > BACKGROUND_DELTA)
        assert changed > 0.01, "the two slider positions give different pictures"
        assert browser.evaluate("document.body.innerText").count(f"step {STEPS} of {STEPS}") >= 1
        errors = browser.console_errors()
        assert not errors, f"console errors: {errors}"
    finally:
        viewer.close()


def test_narutojax_view_command_serves_the_page(browser, run_dir, shots):
    from narutojax.viz.viewer import free_port

    port = free_port()
    command = [sys.executable, "-m", "narutojax.cli", "view", str(run_dir), "--port", str(port), "--step", str(STEPS)]
    server = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = ""
        deadline = time.monotonic() + 120
        while "Ctrl-C" not in line:  # "narutojax view: RUN at URL (Ctrl-C to stop)"
            assert server.poll() is None and time.monotonic() < deadline, f"narutojax view did not come up: {line}"
            line = server.stdout.readline()
        assert f"127.0.0.1:{port}" in line
        browser.goto(f"http://127.0.0.1:{port}")
        image = wait_for(lambda im: drawn(im, MIDDLE) > 0.2, 90, "the mesh of narutojax view", browser)
        browser.screenshot(shots / "viewer_cli.png")
        assert drawn(image, MIDDLE) > 0.2
        errors = browser.console_errors()
        assert not errors, f"console errors: {errors}"
    finally:
        server.terminate()
        server.wait(timeout=20)
