"""The preprocess stage (paper 3.5): crop, then Telea inpainting of the burned-in overlay.

Where the dive gives no ``overlay_mask``, the overlay is found as what stays put while the
scene moves: pixels close to their temporal median in most frames *and* on an edge of the
median image (text, box lines), or bright in many frames at a fixed place (digits that
change). Uniform dark water is stable too but has no edges, so it is not taken.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from poseidon.core.config import merge_conf
from poseidon.core.io import write_json

default_conf = {
    "inpaint_radius": 3,
    "mask_dilate_px": 2,
    "detect_overlay": True,
    "detect_max_frames": 40,
    "stable_tol": 10.0,
    "stable_fraction": 0.6,
    "edge_min": 25.0,
    "bright_level": 200,
    "bright_fraction": 0.25,
    "min_motion": 4.0,
    "min_component_px": 12,
    "max_fraction": 0.2,
}


def apply_crop(image: np.ndarray, crop: list[int] | None) -> np.ndarray:
    """``image[y0:y1, x0:x1]`` for crop ``[x0, y0, x1, y1]`` (None: unchanged)."""
    if not crop:
        return image
    x0, y0, x1, y1 = crop
    h, w = image.shape[:2]
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ValueError(f"crop {crop} does not fit in a {w}x{h} image")
    return image[y0:y1, x0:x1]


def detect_overlay(images: list[np.ndarray], conf: dict | None = None) -> tuple[np.ndarray, dict]:
    """Boolean mask of a burned-in overlay, and what was found (see module docstring)."""
    conf = merge_conf(default_conf, conf, "preprocess")
    step = max(1, len(images) // conf["detect_max_frames"])
    grey = np.stack([cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in images[::step]]).astype(
        np.float32
    )
    info = {"frames_used": int(len(grey))}
    if len(grey) < 3:
        return np.zeros(grey.shape[1:], bool), {**info, "skipped": "fewer than 3 frames"}
    motion = float(np.mean(np.abs(np.diff(grey, axis=0))))
    info["scene_motion"] = motion
    if motion < conf["min_motion"]:
        info["skipped"] = "the scene does not move enough to tell overlay from scene"
        return np.zeros(grey.shape[1:], bool), info
    median = np.median(grey, axis=0)
    stable = np.mean(np.abs(grey - median) < conf["stable_tol"], axis=0)
    edges = cv2.morphologyEx(median, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    bright = np.mean(grey > conf["bright_level"], axis=0)
    cand = ((stable > conf["stable_fraction"]) & (edges > conf["edge_min"])) | (
        bright > conf["bright_fraction"]
    )
    cand = cv2.morphologyEx(cand.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(cand, connectivity=8)
    mask = np.zeros(cand.shape, bool)
    boxes = []
    for i in range(1, n):
        x, y, w, h, area = stats[i]
        if area < conf["min_component_px"]:
            continue
        mask |= labels == i
        boxes.append([int(x), int(y), int(x + w), int(y + h)])
    info.update({"pixels": int(mask.sum()), "fraction": float(mask.mean()), "boxes": boxes})
    if mask.mean() > conf["max_fraction"]:
        info["skipped"] = (
            f"{mask.mean():.0%} of the image looked static: more than an overlay covers, "
            "so nothing is inpainted (give dive.yaml an overlay_mask)"
        )
        return np.zeros(mask.shape, bool), info
    return mask, info


def inpaint(image: np.ndarray, mask: np.ndarray, radius: int = 3, dilate_px: int = 2) -> np.ndarray:
    """Telea fast-marching inpainting (OpenCV) of ``mask``, grown by ``dilate_px``."""
    m = mask.astype(np.uint8) * 255
    if dilate_px > 0:
        m = cv2.dilate(m, np.ones((2 * dilate_px + 1,) * 2, np.uint8))
    if not m.any():
        return image.copy()
    return cv2.inpaint(image, m, radius, cv2.INPAINT_TELEA)


def load_mask(path: Path, shape: tuple[int, int], crop: list[int] | None) -> np.ndarray:
    """The dive's overlay mask (white = overlay), cropped like the frames."""
    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise ValueError(f"{path}: cannot be decoded as an image")
    mask = apply_crop(mask, crop)
    if mask.shape != shape:
        raise ValueError(
            f"{path}: overlay mask is {mask.shape[1]}x{mask.shape[0]} after cropping, "
            f"frames are {shape[1]}x{shape[0]}"
        )
    return mask > 127


def preprocess_images(
    in_dir: Path,
    out_dir: Path,
    overlay_mask: Path | None = None,
    crop: list[int] | None = None,
    conf: dict | None = None,
    threads: int = 1,
) -> tuple[dict, np.ndarray]:
    """Crop and inpaint every frame of ``in_dir`` into ``out_dir``; return report and mask.
    Frames are read, inpainted and written on ``threads`` threads (OpenCV releases the GIL)."""
    conf = merge_conf(default_conf, conf, "preprocess")
    paths = sorted(p for p in Path(in_dir).iterdir() if p.suffix.lower() in {".jpg", ".png"})
    if not paths:
        raise ValueError(f"{in_dir}: no frames to preprocess")

    def read(p: Path) -> np.ndarray:
        im = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if im is None:
            raise ValueError(f"{p}: cannot be decoded as an image")
        return apply_crop(im, crop)

    with ThreadPoolExecutor(max(1, threads)) as pool:
        images = list(pool.map(read, paths))
    shape = images[0].shape[:2]
    report: dict = {"crop": crop, "n_frames": len(images)}
    if overlay_mask is not None:
        mask = load_mask(Path(overlay_mask), shape, crop)
        report["overlay"] = {"source": str(overlay_mask), "pixels": int(mask.sum())}
    elif conf["detect_overlay"]:
        mask, info = detect_overlay(images, conf)
        report["overlay"] = {"source": "detected", **info}
    else:
        mask = np.zeros(shape, bool)
        report["overlay"] = {"source": "none", "pixels": 0}
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for p, im in zip(paths, images, strict=True):
        if im.shape[:2] != shape:
            raise ValueError(f"{p}: frame size {im.shape[1]}x{im.shape[0]} differs from the clip")

    def write(p: Path, im: np.ndarray) -> None:
        out = inpaint(im, mask, conf["inpaint_radius"], conf["mask_dilate_px"])
        if not cv2.imwrite(str(out_dir / f"{p.stem}.png"), out):
            raise OSError(f"{out_dir / (p.stem + '.png')}: cannot write the frame")

    with ThreadPoolExecutor(max(1, threads)) as pool:
        list(pool.map(write, paths, images))
    return report, mask


def run(
    *,
    raw: Path,
    dive_overlay: list[str],
    images: Path,
    report: Path,
    overlay: Path,
    crop: list[int] | None = None,
    conf: dict | None = None,
    threads: int = 1,
) -> Path:
    """The preprocess stage: the frames of ``raw`` cropped and inpainted into ``images``; the
    overlay used (the dive's ``dive_overlay``, if it names one, else detected) to ``overlay``
    and what was done to ``report`` (preprocess.json)."""
    given = Path(dive_overlay[0]) if dive_overlay else None
    result, mask = preprocess_images(raw, images, given, crop, conf, threads)
    if not cv2.imwrite(str(overlay), mask.astype(np.uint8) * 255):
        raise OSError(f"{overlay}: cannot write the overlay mask")
    return write_json(report, result)
