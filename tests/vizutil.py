"""Test helpers for the Meshcat view: a visualizer that records what a scene sends."""

from __future__ import annotations

import numpy as np


class RecordingVis:
    """Records objects, materials, transforms and properties by path, as a Meshcat visualizer receives them."""

    def __init__(self, log=None, path=""):
        self.log = {} if log is None else log
        self.path = path

    def __getitem__(self, key):
        return RecordingVis(self.log, key if key.startswith("/") else f"{self.path}/{key}".lstrip("/"))

    def set_object(self, geometry, material=None):
        entry = self.log.setdefault(self.path, {})
        entry["object"], entry["material"] = geometry, material

    def set_transform(self, matrix=None):
        self.log.setdefault(self.path, {})["transform"] = np.eye(4) if matrix is None else np.array(matrix)

    def set_property(self, key, value):
        self.log.setdefault(self.path, {})[key] = value

    def delete(self):
        for path in [p for p in self.log if p.startswith(self.path)]:
            del self.log[path]
