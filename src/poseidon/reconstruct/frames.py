"""The frames stage: sample a clip (or take the dive's frames), drop blurred frames, geotag.

Frames keep their stem from ``frames/`` (masks and labels refer to it); frames sampled from
a video are named by their index in the sampling, ``000001`` on. Blur is the variance of the
Laplacian; a frame far below the clip's median (``blur_ratio``) is skipped and counted. A
long clip is thinned to ``max_frames`` sharp frames evenly spaced in time, which bounds what
sfm and every later stage handle.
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

default_conf = {"frame_step_s": 1.5, "blur_ratio": 0.25, "jpeg_quality": 95, "max_frames": 300}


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


def nav_at(nav_csv: Path | None, frames: list[dict]) -> list[dict]:
    """lat/lon/depth/heading per frame (``{"stem", "time_s"}``): by frame stem where nav.csv
    names it, else by time."""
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
        if f["stem"] in by_stem:
            out.append({c: float(by_stem[f["stem"]][c]) for c in cols})
        else:
            out.append({c: float(np.interp(f["time_s"], nav["time"], nav[c])) for c in cols})
    return out


def _sampled(manifest: dict, conf: dict):
    """The clip's frames, one at a time (a long clip is never held in memory whole)."""
    if manifest["source"] == "frames":
        step = conf["frame_step_s"]
        for i, p in enumerate(manifest["frames"]):
            yield Frame(Path(p).stem, i * step, _read(Path(p)), p)
    else:
        yield from video_frames(
            Path(manifest["video"]), conf["frame_step_s"], manifest.get("start_s"),
            manifest.get("end_s"),
        )  # fmt: skip


def evenly_spaced(n: int, most: int | None) -> np.ndarray:
    """Indices of at most ``most`` of ``n`` items spread evenly over them, first and last kept
    (all of them where ``most`` is None or not below ``n``)."""
    if most is None or n <= most:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, most)).astype(int))


def extract_frames(manifest: dict, out_dir: Path, conf: dict | None = None) -> dict:
    """Write the sharp frames of one object to ``out_dir``, at most ``max_frames`` of them
    evenly spaced over the clip; return the frames report. Each frame is written (or copied)
    as it is read, and the blurred and thinned-out ones removed once the clip's median
    sharpness is known, so memory stays that of one frame."""
    conf = merge_conf(default_conf, conf, "frames")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = []
    for f in _sampled(manifest, conf):
        src = Path(f.source)
        if manifest["source"] == "frames":
            dst = out_dir / src.name
            shutil.copyfile(src, dst)
        else:
            dst = out_dir / f"{f.stem}.jpg"
            cv2.imwrite(str(dst), f.image, [cv2.IMWRITE_JPEG_QUALITY, conf["jpeg_quality"]])
        score = sharpness(f.image)
        entries.append(
            {"stem": f.stem, "time_s": f.time_s, "sharpness": score, "source": f.source,
             "file": dst.name}
        )  # fmt: skip
    if not entries:
        raise ValueError(f"{manifest['folder']}: no frames could be read")
    floor = conf["blur_ratio"] * float(np.median([e["sharpness"] for e in entries]))
    nav = nav_at(Path(manifest["nav"]) if manifest.get("nav") else None, entries)
    for entry, geo in zip(entries, nav, strict=True):
        entry.update(geo)
    sharp = [e for e in entries if e["sharpness"] >= floor]
    blurred = [e for e in entries if e["sharpness"] < floor]
    keep = set(evenly_spaced(len(sharp), conf["max_frames"]).tolist())
    kept = [e for i, e in enumerate(sharp) if i in keep]
    thinned = [e for i, e in enumerate(sharp) if i not in keep]
    for entry in blurred + thinned:
        (out_dir / entry.pop("file")).unlink()
    return {
        "object_id": manifest["object_id"],
        "source": manifest["source"],
        "frame_step_s": conf["frame_step_s"],
        "blur_threshold": floor,
        "max_frames": conf["max_frames"],
        "n_read": len(entries),
        "n_kept": len(kept),
        "n_blurred": len(blurred),
        "n_thinned": len(thinned),
        "frames": kept,
        "blurred": blurred,
        "thinned": [e["stem"] for e in thinned],
    }


def run(*, manifest: Path, images: Path, report: Path, conf: dict | None = None) -> Path:
    """The frames stage: the sharp frames of the object of ``manifest`` (input.json) into
    ``images``, what was kept and dropped into ``report`` (frames.json)."""
    result = extract_frames(read_json(manifest), images, conf)
    print(
        f"kept {result['n_kept']} of {result['n_read']} frames, {result['n_blurred']} blurred, "
        f"{result['n_thinned']} thinned out (max_frames)",
        file=sys.stderr,
    )
    return write_json(report, result)
