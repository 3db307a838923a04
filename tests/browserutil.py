"""Helpers of the browser tests: Debian's Chromium driven by playwright, Meshcat's scene tree read in the page.

Never ``playwright install``: the tests use ``/usr/bin/chromium`` (``scripts/ensure-chromium.sh``
installs it in ``make test``) and skip, saying why, where it is missing.
"""

from __future__ import annotations

import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("DHKIT_CHROMIUM", "/usr/bin/chromium")
ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-default-apps",
    "--disable-extensions",
    "--mute-audio",
]
SCREENSHOTS = Path(__file__).resolve().parent.parent / "docs" / "screenshots"

# A node of Meshcat's scene tree, without creating it (SceneNode.find would). Its placement is given in
# the z-up frame of /meshcat (three.js's own world is y-up), column-major like three.js.
JS_NODE = """(path) => {
    const root = window.viewer.scene_tree.children["meshcat"];
    if (root === undefined) return null;
    let node = root;
    for (const name of path) { node = node.children[name]; if (node === undefined) return null; }
    root.object.updateMatrixWorld(true);
    const inv = root.object.matrixWorld.clone().invert();
    const m = inv.multiply(node.object.matrixWorld);
    return {matrix: Array.from(m.elements), children: Object.keys(node.children)};
}"""


def chromium_missing_reason() -> str | None:
    """Why the browser tests cannot run here, or None when they can."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright Python package is not installed (pip install 'dhkit[browser]')"
    if not os.access(CHROMIUM, os.X_OK):
        return (
            f"{CHROMIUM} is missing: install Debian's chromium (scripts/ensure-chromium.sh, run by "
            "`make test`); never `playwright install`"
        )
    return None


def skip_without_chromium() -> None:
    reason = chromium_missing_reason()
    if reason:
        print(f"browser test skipped: {reason}", file=sys.stderr)
        pytest.skip(reason)


@contextmanager
def chromium():
    """Debian's Chromium launched through playwright (headless), closed on exit."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


def screenshot_browser():
    """:func:`chromium` for a screenshot script's ``main()``: exits saying why where it is missing; the
    screenshots' folder exists."""
    reason = chromium_missing_reason()
    if reason:
        raise SystemExit(reason)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return chromium()


def open_page(browser, url: str, viewport=(1200, 800)):
    page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
    page.goto(url)
    page.wait_for_function(
        "window.viewer !== undefined && window.viewer.scene_tree !== undefined", timeout=30_000
    )
    return page


def node(page, path: list[str]):
    return page.evaluate(JS_NODE, path)


def wait_for(predicate, timeout: float = 20.0, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")
