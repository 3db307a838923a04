"""The anti-sway status in the Meshcat view: a label with the method, rope length and tuned frequency.

Run as a script to regenerate docs/screenshots/knuckle-anti-sway.png:
``.venv/bin/python tests/test_viz_scene_label.py``.
"""

from __future__ import annotations

import asyncio
import io
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

if __name__ == "__main__":  # run as a script (the screenshots): the checkout on the path for tests.*
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import dhkit
from dhkit.control.shaping import AntiSway
from dhkit.viz.drawer import SceneDrawer
from dhkit.viz.scene_label import status_png, sway_label
from tests.netutil import free_port

SCREENSHOT = Path(__file__).resolve().parent.parent / "docs" / "screenshots" / "knuckle-anti-sway.png"


def test_the_label_says_method_rope_frequency_and_period():
    sway = AntiSway("zvd", default_length=12.0)
    text = sway_label(sway.status().as_dict())
    assert text == "anti-sway ZVD \u00b7 rope 12.0 m \u00b7 0.904 rad/s \u00b7 period 6.95 s"
    fb = AntiSway("feedback", default_length=20.0)
    fb._feedback(0.0)  # no measurement yet: the status says so, on a second line
    assert sway_label(fb.status().as_dict()).splitlines() == [
        "anti-sway feedback \u00b7 rope 20.0 m \u00b7 0.700 rad/s \u00b7 period 8.97 s",
        "feedback: no swing measurement",
    ]
    assert sway_label(AntiSway("off").status().as_dict()) == "anti-sway off"
    assert sway_label(None) is None


def test_the_label_image_is_dark_text_on_a_light_panel():
    from PIL import Image

    png, aspect = status_png("anti-sway ZVD \u00b7 rope 12.0 m\nsecond line")
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGBA")).astype(int)
    assert img.shape[1] / img.shape[0] == pytest.approx(aspect)
    dark = (img[..., :3].sum(axis=2) < 200).mean()
    assert 0.01 < dark < 0.5  # text, on a panel that is mostly light
    assert img[0, 0, 3] < 255  # the panel is slightly transparent


class _FakeScene:
    def __init__(self):
        self.calls = []

    def show_status(self, text):
        self.calls.append(("status", text))

    def update(self, *args):
        self.calls.append(("update",))

    def update_sea(self, *args):
        pass


def test_the_drawer_draws_the_label_in_its_thread_without_a_frame():
    scene = _FakeScene()
    drawer = SceneDrawer(scene, rate=100.0)
    try:
        drawer.submit_status("anti-sway ZV")
        for _ in range(200):
            if scene.calls:
                break
            threading.Event().wait(0.01)
        assert scene.calls[0] == ("status", "anti-sway ZV")
        drawer.submit(np.zeros(4))
        for _ in range(200):
            if ("update",) in scene.calls:
                break
            threading.Event().wait(0.01)
        assert ("update",) in scene.calls and drawer.frames == 1
    finally:
        drawer.close()


# ---- in the browser: the server's status reaches the page ------------------------------------------------
def _serve_and_view(robot, meshcat_port: int, ready: list, stop: threading.Event, done: list) -> None:
    """A server with ZVD anti-sway and the Meshcat view client following it (in a thread of its own)."""
    from dhkit.net.server import ControlServer, ServerConfig
    from dhkit.viz.view_client import run_view_async

    async def main():
        server = ControlServer(robot, solver="dls", config=ServerConfig(port=0, rate=20.0))
        server.controller.set_anti_sway(AntiSway("zvd", default_length=12.0))
        await server.start()
        try:
            view = asyncio.create_task(run_view_async(
                robot, *server.address, meshcat_port=meshcat_port, duration=60.0, on_ready=ready.append,
                q0=np.radians([30.0, 35.0, -70.0, 0.0]) + np.array([0, 0, 0, 4.0]), q_sub0=np.array([12.0])))
            while not stop.is_set() and not view.done():
                await asyncio.sleep(0.05)
            view.cancel()
            try:
                await view
            except asyncio.CancelledError:
                pass
        finally:
            await server.stop()

    try:
        asyncio.run(asyncio.wait_for(main(), 90.0))
    except BaseException as exc:  # noqa: BLE001 - handed to the test thread
        done.append(exc)
    else:
        done.append(None)


def capture(browser, path: Path | None = None) -> tuple[bytes, dict]:
    from tests.browserutil import node, open_page, wait_for

    robot = dhkit.load_robot("knuckle")
    ready, done, stop = [], [], threading.Event()
    thread = threading.Thread(target=_serve_and_view, args=(robot, free_port(), ready, stop, done), daemon=True)
    thread.start()
    try:
        wait_for(lambda: ready or done, timeout=60.0, what="the Meshcat view")
        assert ready, f"the view ended before it was ready: {done[0]!r}"
        url = ready[0]
        page = open_page(browser, url)
        try:
            label = wait_for(lambda: node(page, ["dhkit", "status"]), what="the anti-sway label in the page")
            page.wait_for_timeout(800)
            png = page.screenshot(path=None if path is None else str(path))
        finally:
            page.close()
    finally:
        stop.set()
        thread.join(30.0)
    assert not thread.is_alive()
    return png, label


@pytest.mark.browser
def test_the_view_shows_the_servers_anti_sway_status(browser):
    from PIL import Image

    png, label = capture(browser)
    m = np.array(label["matrix"]).reshape(4, 4).T
    assert np.allclose(m[:3, 1], [0, 0, 1], atol=1e-6)  # upright
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    # the light panel (the sky is blue, nothing else is near white) lies in the upper half, wholly in the page
    light = img.min(axis=2) > 225
    rows = np.nonzero(light.sum(axis=1) > 150)[0]  # rows crossing the panel (150+ light pixels in a row)
    assert rows.size > 10, "no label panel in the page"
    cols = np.nonzero(light[rows].sum(axis=0) > 0.5 * rows.size)[0]
    assert rows.min() > 5 and rows.max() < img.shape[0] // 2 and cols.min() > 5 and cols.max() < img.shape[1] - 5
    panel = img[rows.min():rows.max() + 1, cols.min():cols.max() + 1]
    assert (panel.sum(axis=2) < 450).mean() > 0.02  # dark (anti-aliased) text on it


if __name__ == "__main__":
    from tests.browserutil import screenshot_browser

    with screenshot_browser() as b:
        capture(b, SCREENSHOT)
    print(f"wrote {SCREENSHOT}", file=sys.stderr)


def test_the_label_shows_the_operators_notices_until_their_opposite_clears_them():
    from dhkit.viz.scene_label import ViewLabel

    label = ViewLabel()
    assert label.text is None
    assert label.take({"type": "status", "event": "anti_sway", "anti_sway": AntiSway("zvd").status().as_dict()})
    out = {"type": "status", "event": "out_of_reach", "message": "target out of reach: the arm stays 84.2 mm from it"}
    assert label.take(out) and label.text.splitlines()[1] == out["message"]
    assert label.take({"type": "status", "event": "falling_behind", "message": "the control loop is falling behind"})
    assert len(label.text.splitlines()) == 3
    assert label.take({"type": "status", "event": "in_reach", "message": "back"})
    assert "out of reach" not in label.text and "falling behind" in label.text
    assert not label.take({"type": "status", "event": "deadman", "message": "dead man"})  # not on the label
    assert label.take({"type": "status", "event": "on_time", "message": "ok"})
    assert label.text.startswith("anti-sway ZVD") and len(label.text.splitlines()) == 1
