"""The Meshcat view in a real browser: headless Chromium (Debian's) driven by playwright.

Never ``playwright install``: the test uses ``/usr/bin/chromium`` (``scripts/ensure-chromium.sh``
installs it in ``make test``) and skips, saying why, where it is missing.

Run as a script to regenerate the screenshots in docs/screenshots/:
``.venv/bin/python tests/test_viz_view_client_browser.py``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

if __name__ == "__main__":  # run as a script (the screenshots): the checkout on the path for tests.*
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import dhkit
from tests.browserutil import SCREENSHOTS, node, open_page, screenshot_browser, wait_for
from tests.procutil import read_after

# Postures that show each robot's joints bent (SI: rad, m); the crane's hook on 12 m of rope.
POSES = {
    "knuckle": (np.radians([30.0, 35.0, -70.0, 0.0]) + np.array([0, 0, 0, 4.0]), np.array([12.0])),
    "scara": (np.array([0.5, 1.0, 0.1, 0.0]), None),
    "youbot": (np.array([0.5, 0.6, -0.9, 0.5, 0.0]), None),
    # the robots of issue 10
    "ur5e": (np.array([0.5, -1.2, 1.5, -1.0, -1.5, 0.0]), None),
    "panda": (np.array([0.3, -0.5, 0.2, -2.0, 0.1, 1.6, 0.7]), None),
    "iiwa14": (np.array([0.5, 0.6, 0.0, -1.2, 0.0, 0.8, 0.0]), None),
    "irb120": (np.array([0.5, 0.3, 0.2, 0.0, 0.6, 0.0]), None),
    "puma560": (np.array([0.5, 0.6, -1.5, 0.0, 0.5, 0.0]), None),
    "gen3": (np.array([0.5, 0.6, 0.0, 1.5, 0.0, 0.8, 0.0]), None),
    "stiffboom": (np.radians([30.0, 35.0, 0.0]) + np.array([0, 0, 5.0]), np.array([15.0])),
    "sts": (np.array([0.0, 60.0]), np.array([40.0])),
}

pytestmark = pytest.mark.browser

def robot_pixels(png: bytes) -> tuple[float, tuple[int, int, int, int]]:
    """Fraction of the image in the links' yellow, and the bounding box of those pixels (x0, y0, x1, y1)."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    yellow = (r > 150) & (g > 100) & (b < 90) & (r - b > 110)
    ys, xs = np.nonzero(yellow)
    if xs.size == 0:
        return 0.0, (0, 0, 0, 0)
    return float(yellow.mean()), (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))


def capture(browser, robot_name: str, path: Path | None = None) -> bytes:
    """A screenshot of the robot's view in a posture of :data:`POSES`."""
    from dhkit.viz.view_client import open_view

    robot = dhkit.load_robot(robot_name)
    q, q_sub = POSES[robot_name]
    with open_view(robot) as view:
        page = open_page(browser, view.web_url)
        try:
            # The page asks the server for the whole scene when it connects; then our update arrives.
            view.scene.update(q, q_sub, target=robot.position(q))
            link = view.scene.link_paths[-1].split("/")
            # In the page's world the scene is shifted by -view_center (see RobotScene.frame_camera).
            expected = _segment_middle(view.scene, -1) - view.scene.view_center

            def arrived():
                found = node(page, link)
                return found and np.allclose(
                    np.array(found["matrix"]).reshape(4, 4).T[:3, 3],
                    expected,
                    atol=1e-3 * robot.workspace.reach,
                )

            wait_for(arrived, what="the posture to reach the page")
            page.wait_for_timeout(300)
            png = page.screenshot(path=None if path is None else str(path))
        finally:
            page.close()
    return png


def _segment_middle(scene, j: int) -> np.ndarray:
    from dhkit.viz.scene_shapes import skeleton

    pts = skeleton(scene.robot, scene.q).points
    j = j % (len(pts) - 1)
    return 0.5 * (pts[j] + pts[j + 1])


@pytest.mark.parametrize("name", dhkit.shipped_robots())
def test_each_robot_is_drawn_lit_and_framed(browser, name):
    png = capture(browser, name)
    fraction, (x0, y0, x1, y1) = robot_pixels(png)
    assert fraction > 0.003, f"{name}: the robot's links hardly show ({fraction:.4f} of the image)"
    # Framed: the links lie inside the picture, not cut by its edges, and fill a fair part of it.
    assert x0 > 5 and y0 > 5 and x1 < 1195 and y1 < 795, (
        f"{name}: the robot is cut by the frame {x0, y0, x1, y1}"
    )
    assert (x1 - x0) > 150 or (y1 - y0) > 150, f"{name}: the robot is tiny ({x1 - x0} x {y1 - y0} px)"


def test_scene_tree_has_the_links_and_they_move(browser):
    from dhkit.viz.view_client import open_view

    robot = dhkit.load_robot("knuckle")
    with open_view(robot) as view:
        page = open_page(browser, view.web_url)
        try:
            robot_node = wait_for(lambda: node(page, ["dhkit", "robot"]), what="the robot in the scene tree")
            names = set(robot_node["children"])
            expected = {p.split("/")[-1] for p in view.scene.link_paths}
            assert expected <= names
            assert {f"joint_{j.name}" for j in robot.joints} <= names and "tool" in names
            assert node(page, ["dhkit", "winch", "hook"]) is not None
            link = view.scene.link_paths[2].split("/")  # the main boom
            before = np.array(node(page, link)["matrix"])
            view.scene.update(robot.home + np.radians([40.0, 30.0, -20.0, 0.0]))
            wait_for(
                lambda: not np.allclose(np.array(node(page, link)["matrix"]), before),
                what="the boom to move in the page",
            )
        finally:
            page.close()


def test_dhkit_run_drives_the_robot_in_the_page(browser):
    """The whole chain: scripted input -> server -> Meshcat view client -> the browser's scene tree."""
    import signal
    import subprocess

    env = dict(os.environ, COLUMNS="200")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dhkit_cli.main",
            "run",
            "--robot",
            "knuckle",
            "--input",
            "script",
            "--port",
            "0",
            "--period",
            "8",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        url, lines = read_after(proc, "Meshcat view:")
        assert url, "".join(lines)
        page = open_page(browser, url)
        try:
            robot_node = wait_for(lambda: node(page, ["dhkit", "robot"]), what="the robot in the scene tree")
            assert {"link_00", "link_01", "link_02", "link_03", "link_04", "tool", "joint_slew"} <= set(
                robot_node["children"]
            )
            boom = ["dhkit", "robot", "link_02"]
            hook = ["dhkit", "winch", "hook"]
            first = np.array(wait_for(lambda: node(page, boom), what="the boom")["matrix"])
            first_hook = np.array(node(page, hook)["matrix"])
            wait_for(
                lambda: not np.allclose(np.array(node(page, boom)["matrix"]), first, atol=1e-4),
                what="the boom to move as commands arrive",
            )
            wait_for(
                lambda: not np.allclose(np.array(node(page, hook)["matrix"]), first_hook, atol=1e-4),
                what="the hook to move",
            )
        finally:
            page.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 128 + signal.SIGTERM
    finally:
        proc.kill()
        proc.wait()


def main() -> None:
    """Regenerate docs/screenshots/<robot>.png."""
    with screenshot_browser() as b:
        for name in dhkit.shipped_robots():
            out = SCREENSHOTS / f"{name}.png"
            capture(b, name, out)
            print(out)


if __name__ == "__main__":
    main()
