"""The ROV's burned-in overlay: clock, depth, heading, altitude, position, a crosshair and
frame brackets, at fixed pixel positions; ``overlay`` is the mask the preprocess stage inpaints.

Every text is drawn clipped to its field's box, and the mask is the union of the boxes and the
dilated marks, so the mask covers every overlay pixel of every frame whatever the texts say.
"""

from __future__ import annotations

from datetime import datetime

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
_TEMPLATES = {
    "clock": ("tl", 0, "8888-88-88 88:88:88"),
    "depth": ("tl", 1, "DEPTH 8888.8 M"),
    "heading": ("tr", 0, "HDG 888.8"),
    "altitude": ("tr", 1, "ALT 88.88 M"),
    "position": ("bl", 0, "88 88.8888N 888 88.8888W"),
    "label": ("br", 0, "CURV-21 CAM 2"),
}


class Hud:
    """Overlay layout for frames of ``width`` x ``height`` pixels."""

    def __init__(self, width: int, height: int):
        self.width, self.height = width, height
        self.scale = 0.75 * width / 1280.0
        self.thickness = max(1, int(round(2 * width / 1280.0)))
        margin = int(round(0.02 * width))
        pad = self.thickness + 3
        self.boxes: dict[str, tuple[int, int, int, int]] = {}
        self.origins: dict[str, tuple[int, int]] = {}
        for name, (corner, line, template) in _TEMPLATES.items():
            (tw, th), base = cv2.getTextSize(template, FONT, self.scale, self.thickness + 2)
            step = int(round(1.6 * th))
            x0 = margin if corner[1] == "l" else width - margin - tw
            if corner[0] == "t":
                y_base = margin + th + line * step
            else:
                y_base = height - margin - base - line * step
            self.origins[name] = (x0, y_base)
            self.boxes[name] = (
                max(x0 - pad, 0),
                max(y_base - th - pad, 0),
                min(x0 + tw + pad, width),
                min(y_base + base + pad, height),
            )
        self.mask = self._mask()

    def _marks(self, img: np.ndarray, color) -> None:
        """Centre crosshair and corner brackets of the framing box."""
        w, h, t = self.width, self.height, self.thickness
        cx, cy = w // 2, h // 2
        arm, gap = int(0.02 * w), int(0.006 * w)
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            p0 = (cx + dx * gap, cy + dy * gap)
            p1 = (cx + dx * (gap + arm), cy + dy * (gap + arm))
            cv2.line(img, p0, p1, color, t, cv2.LINE_AA)
        bx, by, leg = int(0.3 * w), int(0.28 * h), int(0.04 * w)
        for sx in (-1, 1):
            for sy in (-1, 1):
                corner = (cx + sx * bx, cy + sy * by)
                cv2.line(img, corner, (corner[0] - sx * leg, corner[1]), color, t, cv2.LINE_AA)
                cv2.line(img, corner, (corner[0], corner[1] - sy * leg), color, t, cv2.LINE_AA)

    def _mask(self) -> np.ndarray:
        mask = np.zeros((self.height, self.width), np.uint8)
        for x0, y0, x1, y1 in self.boxes.values():
            mask[y0:y1, x0:x1] = 255
        marks = np.zeros_like(mask)
        self._marks(marks, 255)
        marks = cv2.dilate(marks, np.ones((5, 5), np.uint8))
        return np.maximum(mask, marks)

    def draw(self, img: np.ndarray, texts: dict[str, str]) -> np.ndarray:
        """Burn the overlay into ``img`` (H, W, 3 uint8, in place): white text, dark outline."""
        self._marks(img, (225, 225, 225))
        for name, text in texts.items():
            x0, y0, x1, y1 = self.boxes[name]
            ox, oy = self.origins[name]
            sub = np.ascontiguousarray(img[y0:y1, x0:x1])
            org = (ox - x0, oy - y0)
            cv2.putText(
                sub, text, org, FONT, self.scale, (10, 10, 10), self.thickness + 2, cv2.LINE_AA
            )
            cv2.putText(
                sub, text, org, FONT, self.scale, (240, 240, 230), self.thickness, cv2.LINE_AA
            )
            img[y0:y1, x0:x1] = sub
        return img


def _dm(value: float, hemis: str) -> str:
    """Degrees and decimal minutes, as ROV navigation displays write positions."""
    deg = int(abs(value))
    minutes = (abs(value) - deg) * 60.0
    return f"{deg} {minutes:07.4f}{hemis}"


def hud_texts(
    clock: datetime, depth_m: float, heading_deg: float, altitude_m: float, lat: float, lon: float
) -> dict[str, str]:
    """The overlay's texts for one frame."""
    return {
        "clock": clock.strftime("%Y-%m-%d %H:%M:%S"),
        "depth": f"DEPTH {depth_m:6.1f} M",
        "heading": f"HDG {heading_deg % 360.0:5.1f}",
        "altitude": f"ALT {altitude_m:5.2f} M",
        "position": f"{_dm(lat, 'N' if lat >= 0 else 'S')} {_dm(lon, 'E' if lon >= 0 else 'W')}",
        "label": "CURV-21 CAM 2",
    }
