"""The frames stage: sample a clip (or take the dive's frames), drop blurred frames, geotag.

Frames keep their stem from ``frames/`` (masks and labels refer to it); frames sampled from
a video are named by their index in the sampling, ``000001`` on. Blur is the variance of the
Laplacian; a frame far below the clip's median (``blur_ratio``) is skipped and counted.
"""

from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, write_json

default_conf = {"frame_step_s": 1.5, "blur_ratio": 0.25, "jpeg_quality": 95}


@dataclass
class Frame:
    stem: str
    time_s: float
    image: np.ndarray | None
    source: str


def sharpness(image: np.ndarray) -> float:
    """Variance of the Laplacian of the grey image: low for blurred frames."""
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    return float(cv2.Laplacian(grey, cv2.CV_64F).var())


def _read(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{path}: cannot be decoded as an image")
    return image


def video_frames(path: Path, step_s: float, start_s: float | None, end_s: float | None):
    """Yield a Frame every ``step_s`` seconds of the clip between start_s and end_s."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"{path}: cannot be opened as a video")
    fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    if fps <= 0 or n <= 0:
        raise ValueError(f"{path}: video reports no frame rate or no frames")
    duration = n / fps
    t, k = (start_s or 0.0), 1
    stop = min(end_s, duration) if end_s is not None else duration
    if t >= stop:
        raise ValueError(f"{path}: start_s={t} is past the end of the {duration:.1f} s clip")
    try:
        while t < stop:
            cap.set(cv2.CAP_PROP_POS_FRAMES, round(t * fps))
            ok, image = cap.read()
            if not ok:
                break
            yield Frame(f"{k:06d}", t, image, f"{path.name}@{t:.3f}s")
            t += step_s
            k += 1
    finally:
        cap.release()


def nav_at(nav_csv: Path | None, frames: list[Frame]) -> list[dict]:
    """lat/lon/depth/heading per frame: by frame stem where nav.csv names it, else by time."""
    if nav_csv is None:
        return [{} for _ in frames]
    nav = pd.read_csv(nav_csv, dtype={"frame": str})
    by_stem = {}
    if "frame" in nav:
        by_stem = {str(r["frame"]): r for _, r in nav.iterrows()}
    cols = [c for c in ("lat", "lon", "depth_m", "heading_deg") if c in nav]
    nav = nav.sort_values("time")
    out = []
    for f in frames:
        if f.stem in by_stem:
            out.append({c: float(by_stem[f.stem][c]) for c in cols})
        else:
            out.append({c: float(np.interp(f.time_s, nav["time"], nav[c])) for c in cols})
    return out


def extract_frames(manifest: dict, out_dir: Path, conf: dict | None = None) -> dict:
    """Write the sharp frames of one object to ``out_dir``; return the frames report."""
    conf = merge_conf(default_conf, conf, "frames")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if manifest["source"] == "frames":
        step = conf["frame_step_s"]
        frames = [Frame(Path(p).stem, i * step, None, p) for i, p in enumerate(manifest["frames"])]
        for f in frames:
            f.image = _read(Path(f.source))
    else:
        frames = list(
            video_frames(
                Path(manifest["video"]),
                conf["frame_step_s"],
                manifest.get("start_s"),
                manifest.get("end_s"),
            )
        )
    if not frames:
        raise ValueError(f"{manifest['folder']}: no frames could be read")
    scores = np.array([sharpness(f.image) for f in frames])
    floor = conf["blur_ratio"] * float(np.median(scores))
    nav = nav_at(Path(manifest["nav"]) if manifest.get("nav") else None, frames)
    kept, blurred = [], []
    for f, score, geo in zip(frames, scores, nav, strict=True):
        entry = {"stem": f.stem, "time_s": f.time_s, "sharpness": float(score), "source": f.source}
        entry.update(geo)
        if score < floor:
            blurred.append(entry)
            continue
        src = Path(f.source)
        if manifest["source"] == "frames":
            dst = out_dir / src.name
            shutil.copyfile(src, dst)
        else:
            dst = out_dir / f"{f.stem}.jpg"
            cv2.imwrite(str(dst), f.image, [cv2.IMWRITE_JPEG_QUALITY, conf["jpeg_quality"]])
        entry["file"] = dst.name
        kept.append(entry)
    return {
        "object_id": manifest["object_id"],
        "source": manifest["source"],
        "frame_step_s": conf["frame_step_s"],
        "blur_threshold": floor,
        "n_read": len(frames),
        "n_kept": len(kept),
        "n_blurred": len(blurred),
        "frames": kept,
        "blurred": blurred,
    }


def run(*, manifest: Path, images: Path, report: Path, conf: dict | None = None) -> Path:
    """The frames stage: the sharp frames of the object of ``manifest`` (input.json) into
    ``images``, what was kept and dropped into ``report`` (frames.json)."""
    result = extract_frames(read_json(manifest), images, conf)
    print(
        f"kept {result['n_kept']} of {result['n_read']} frames, {result['n_blurred']} blurred",
        file=sys.stderr,
    )
    return write_json(report, result)
