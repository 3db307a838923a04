"""The drawer thread: draws a scene's newest state at most ``rate`` times a second, off the event loop."""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from dhkit.viz.meshcat_server import batched
from dhkit.viz.scene import RobotScene

log = logging.getLogger(__name__)


class SceneDrawer:
    """Draws the latest state in a thread of its own, at most ``rate`` times a second.

    Each Meshcat update is a series of ZMQ round trips (milliseconds); drawing off the event loop keeps
    the view client's feedback to the server on time. Only the newest state is drawn: a slow browser
    or server drops frames, never delays the control loop.
    """

    def __init__(self, scene: RobotScene, rate: float = 30.0):
        self.scene = scene
        self.period = 1.0 / rate
        self.frames = 0
        self.error: BaseException | None = None
        self._latest: tuple | None = None
        self._stop = False
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._loop, name="meshcat-drawer", daemon=True)
        self._thread.start()

    def submit(self, q, q_sub=None, target=None, sea=None) -> None:
        """The newest state; ``sea`` is ``(vessel_pose (6,), elevation [m], hook (3,) or None[, t [s]])`` at sea."""
        with self._cv:
            self._latest = (
                np.array(q, dtype=float),
                None if q_sub is None else np.array(q_sub, dtype=float),
                None if target is None else np.array(target, dtype=float),
                sea,
            )
            self._cv.notify()

    _status: str | None = None  # anti-sway: the label text waiting to be drawn (see submit_status)
    _status_new = False

    def submit_status(self, text: str | None) -> None:
        """The anti-sway label's new text (drawn with the next frame, in the drawer's thread)."""
        with self._cv:
            self._status, self._status_new = text, True
            self._cv.notify()

    def _loop(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._stop or self._latest is not None or self._status_new)
                if self._stop:
                    return
                item, self._latest = self._latest, None
                status, new_status, self._status_new = self._status, self._status_new, False
            started = time.monotonic()
            try:
                if new_status:
                    self.scene.show_status(status)
                if item is None:
                    continue
                with batched(getattr(self.scene, "vis", None)):  # one round trip, one render in the browser, per frame
                    self.scene.update(*item[:3])
                    if item[3] is not None:
                        self.scene.update_sea(*item[3])
                self.frames += 1
            except Exception as exc:  # the Meshcat server went away: stop drawing, keep the client alive
                log.warning("the Meshcat view stopped drawing: %s", exc)
                self.error = exc
                return
            time.sleep(max(0.0, self.period - (time.monotonic() - started)))

    def close(self, timeout: float = 2.0) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout)


__all__ = ["SceneDrawer"]
