"""The view's label: the anti-sway status and the operator's notices, rendered to a PNG drawn over the scene."""

from __future__ import annotations

import io

import numpy as np

# status events shown on the view's label: event -> (which line, shown (True) or cleared (False))
NOTICE_EVENTS = {"out_of_reach": ("reach", True), "in_reach": ("reach", False),
                 "falling_behind": ("lag", True), "on_time": ("lag", False)}


class ViewLabel:
    """The text of the view's label: the anti-sway line and the operator's current notices (out of reach, the
    loop falling behind), each line set by its status event and cleared by its opposite."""

    def __init__(self):
        self.sway: str | None = None
        self.notices: dict[str, str | None] = {}

    def take(self, msg: dict) -> bool:
        """Read a server message; True when it changed the label."""
        event = msg.get("event") if msg.get("type") == "status" else None
        if event == "anti_sway":
            self.sway = sway_label(msg.get("anti_sway"))
            return True
        if event in NOTICE_EVENTS:
            kind, shown = NOTICE_EVENTS[event]
            self.notices[kind] = str(msg.get("message", "")) if shown else None
            return True
        return False

    @property
    def text(self) -> str | None:
        return "\n".join(t for t in (self.sway, *self.notices.values()) if t) or None


def sway_label(status: dict | None) -> str | None:
    """The view's anti-sway line for a status ``anti_sway`` dict (``SwayStatus.as_dict()``; the welcome's and
    the ``anti_sway`` status events'): method, rope length, tuned frequency and period; None without one."""
    if not status:
        return None
    method = str(status.get("method", "off"))
    if method == "off":
        return "anti-sway off"
    parts = [f"anti-sway {method.upper() if method != 'feedback' else method}"]
    if status.get("rope_length") is not None:
        parts.append(f"rope {float(status['rope_length']):.1f} m")
    if status.get("omega") is not None:
        parts.append(f"{float(status['omega']):.3f} rad/s")
    if status.get("period") is not None:
        parts.append(f"period {float(status['period']):.2f} s")
    text = " \u00b7 ".join(parts)
    if status.get("message"):
        text += "\n" + str(status["message"])
    return text


def status_png(text: str, font_size: int = 40) -> tuple[bytes, float]:
    """``text`` rendered dark on a light, slightly transparent panel: ``(PNG bytes, width / height)``."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default(size=font_size)
    lines = text.split("\n")
    probe = ImageDraw.Draw(Image.new("RGBA", (1, 1)))
    boxes = [probe.textbbox((0, 0), line, font=font) for line in lines]
    pad = font_size // 2
    line_h = int(font_size * 1.3)
    width = max(b[2] - b[0] for b in boxes) + 2 * pad
    height = line_h * len(lines) + 2 * pad
    image = Image.new("RGBA", (width, height), (255, 255, 255, 215))
    draw = ImageDraw.Draw(image)
    for k, line in enumerate(lines):
        draw.text((pad, pad + k * line_h), line, fill=(20, 30, 60, 255), font=font)
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return buf.getvalue(), width / height



def draw_label(node, text: str | None, reach: float, view_center: np.ndarray, top: float) -> None:
    """``text`` (lines split at newlines) on the Meshcat ``node``, over the robot: halfway from the view's
    centre ``view_center (3,)`` to the workspace's top ``top`` [m], sized from ``reach`` [m]; None or empty
    hides it."""
    import meshcat.geometry as g

    if not text:
        node.set_property("visible", False)
        return
    png, aspect = status_png(text)
    height = 0.06 * reach * max(1, text.count("\n") + 1)
    width = height * aspect
    node.set_object(
        g.Box([width, height, 1e-4 * reach]),
        g.MeshBasicMaterial(map=g.ImageTexture(image=g.PngImage(png)), transparent=True),
    )
    up = np.array([0.0, 0.0, 1.0])
    facing = np.array([1.0, -1.35, 0.0]) / np.hypot(1.0, 1.35)  # the default camera's side, horizontal
    right = np.cross(up, facing)
    where = view_center + np.array([0.0, 0.0, 0.55 * max(top - view_center[2], height)])
    place = np.eye(4)
    place[:3, :3] = np.column_stack([right, up, facing])
    place[:3, 3] = where
    node.set_transform(place)
    node.set_property("visible", True)


__all__ = ["NOTICE_EVENTS", "ViewLabel", "draw_label", "status_png", "sway_label"]
