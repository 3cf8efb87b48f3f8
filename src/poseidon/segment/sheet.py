"""QA picture of the segment stage: masks (red) and boxes (orange) over a spread of frames.

Frames are taken evenly over the clip, missing ones included (marked with why), so that a
glance shows whether the backend followed the object through the whole clip, as in the
paper's Figure of the segmentation.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

RED = (40, 40, 230)
ORANGE = (0, 140, 255)
"""BGR colours: mask, box."""


def _label(tile: np.ndarray, text: str, colour=(255, 255, 255)) -> None:
    scale = max(0.35, tile.shape[1] / 900)
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    cv2.rectangle(tile, (0, 0), (w + 6, h + base + 6), (0, 0, 0), -1)
    cv2.putText(tile, text, (3, h + 3), cv2.FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv2.LINE_AA)


def overlay_tile(image: np.ndarray, mask: np.ndarray | None, row: Mapping, width: int):
    """One frame scaled to ``width`` with its mask tinted, outlined and boxed, and labelled."""
    f = width / image.shape[1]
    tile = cv2.resize(image, (width, round(image.shape[0] * f)), interpolation=cv2.INTER_AREA)
    stem = row.get("stem", "")
    if mask is None:
        _label(tile, f"{stem} no mask: {row.get('reason', '')}"[:70], RED)
        return tile
    small = cv2.resize(mask.astype(np.uint8), tile.shape[1::-1], cv2.INTER_NEAREST) > 0
    tile[small] = (0.55 * tile[small] + 0.45 * np.array(RED)).astype(np.uint8)
    contours, _ = cv2.findContours(small.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(tile, contours, -1, RED, 1, cv2.LINE_AA)
    if row.get("box"):
        x0, y0, x1, y1 = (round(v * f) for v in row["box"])
        cv2.rectangle(tile, (x0, y0), (x1, y1), ORANGE, 1, cv2.LINE_AA)
    score = row.get("score")
    text = f"{stem} {row.get('backend', '')}" + (f" {score:.2f}" if score is not None else "")
    _label(tile, text)
    return tile


def masks_sheet(
    images: Mapping[str, Path],
    report: Mapping,
    masks_dir: Path,
    out: Path,
    n_frames: int = 12,
    columns: int = 4,
    tile_width: int = 320,
) -> Path:
    """Write a grid of up to ``n_frames`` frames with their masks from ``report`` (masks.json);
    with no frames (sfm failed, so none was undistorted) a picture of the status alone."""
    stems = sorted(images)
    picks = (
        [stems[i] for i in np.unique(np.linspace(0, len(stems) - 1, n_frames).round().astype(int))]
        if stems
        else []
    )
    tiles = [] if stems else [np.zeros((tile_width * 9 // 16, tile_width, 3), np.uint8)]
    if not stems:
        _label(tiles[0], str(report.get("status", "no frames")))
    for stem in picks:
        image = cv2.imread(str(images[stem]), cv2.IMREAD_COLOR)
        if image is None:
            raise ValueError(f"{images[stem]}: cannot be decoded as an image")
        row = {"stem": stem, **report["frames"].get(stem, {"reason": "not segmented"})}
        mask = None
        if row.get("mask"):
            mask = cv2.imread(str(Path(masks_dir) / row["mask"]), cv2.IMREAD_GRAYSCALE) > 0
        tiles.append(overlay_tile(image, mask, row, tile_width))
    h = max(t.shape[0] for t in tiles)
    tiles = [cv2.copyMakeBorder(t, 0, h - t.shape[0], 0, 0, cv2.BORDER_CONSTANT) for t in tiles]
    while len(tiles) % columns:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + columns]) for i in range(0, len(tiles), columns)]
    sheet = np.vstack(rows)
    title = (
        f"segment: {report.get('backend')} - {report.get('n_masks')} of "
        f"{report.get('n_frames')} frames masked, {len(report.get('missing', []))} missing"
    )
    header = np.zeros((28, sheet.shape[1], 3), np.uint8)
    cv2.putText(header, title, (6, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), np.vstack([header, sheet])):
        raise OSError(f"{out}: cannot write the QA picture")
    return out
