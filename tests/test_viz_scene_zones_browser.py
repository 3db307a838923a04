"""The keep-out zones in a real browser (headless Chromium, as tests/test_viz_view_client_browser.py): the
crane's deck and bridge drawn translucent, the deck lit red after the controller stopped the jib at it.

Run as a script to regenerate docs/screenshots/knuckle-keepout.png:
``.venv/bin/python tests/test_viz_scene_zones_browser.py``.
"""

from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
import pytest

if __name__ == "__main__":  # run as a script (the screenshots): the checkout on the path for tests.*
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import dhkit
from tests.browserutil import SCREENSHOTS, node, open_page, screenshot_browser, wait_for

pytestmark = pytest.mark.browser


def stopped_at_the_deck(robot):
    """Drive the controller (position mode, dls) down towards the deck until the keep-out stage cuts it."""
    from dhkit.control import ControlInput, Controller, SimulatedActuators

    ctl = Controller(robot, "dls", mode="position")
    act = SimulatedActuators(robot, q0=np.radians([-40.0, 0.0, -60.0, 0.0]), q_sub0=np.array([6.0]))
    for _ in range(3000):
        cmd = ctl.step(ControlInput(np.array([-0.3, 0.2, -0.5])), act.theta, 0.05, theta_sub_a=act.theta_sub)
        act.step(cmd, 0.05)
        if cmd.keepout:
            return cmd
    raise AssertionError("the controller never reached the deck")


def red_fraction(png: bytes) -> float:
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return float(((r > 150) & (g < 90) & (b < 90)).mean())


def capture(browser, path: Path | None = None) -> tuple[bytes, bytes]:
    """Screenshots before and after the stop: zones unlit, then the deck lit."""
    from dhkit.viz.view_client import open_view

    robot = dhkit.load_robot("knuckle")
    cmd = stopped_at_the_deck(robot)
    with open_view(robot) as view:
        page = open_page(browser, view.web_url)
        try:
            view.scene.build_sea()
            view.scene.update(cmd.q, cmd.q_sub)
            wait_for(lambda: node(page, ["dhkit", "zones", "deck"]), what="the zones to reach the page")
            page.wait_for_timeout(500)
            before = page.screenshot()
            view.scene.stopped_zone = cmd.keepout
            view.scene.update(cmd.q, cmd.q_sub)
            page.wait_for_timeout(800)
            after = page.screenshot(path=None if path is None else str(path))
        finally:
            page.close()
    return before, after


@pytest.mark.slow
def test_the_zone_that_stopped_the_crane_is_lit_in_the_page(browser):
    before, after = capture(browser)
    assert red_fraction(after) > red_fraction(before) + 0.005


def main() -> None:
    out = SCREENSHOTS / "knuckle-keepout.png"
    with screenshot_browser() as b:
        before, after = capture(b, out)
    print(out, f"red before {red_fraction(before):.3f}, after {red_fraction(after):.3f}")


if __name__ == "__main__":
    main()
