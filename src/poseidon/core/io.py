"""Small file helpers shared by the stages: JSON with numpy values and no NaN, atomic writes,
one image reader, and the status a stage passes on."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import cv2
import numpy as np


def _default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def _finite(obj):
    """``obj`` with every NaN or infinite float replaced by None (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    if isinstance(obj, np.floating):
        return _finite(float(obj))
    return obj


def write_json(path: str | Path, data: dict) -> Path:
    """Write ``data`` as indented JSON through a temporary file, so a crash leaves no half
    file; NaN and infinities become null (the key's status or context says why)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w") as fh:
            json.dump(_finite(data), fh, indent=1, default=_default, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def read_json(path: str | Path) -> dict:
    with open(path) as fh:
        return json.load(fh)


def read_image(path: str | Path, mode: str = "rgb") -> np.ndarray:
    """An image file as uint8 ``rgb`` (H, W, 3), ``bgr`` (OpenCV's order) or ``grey`` (H, W);
    ValueError naming the file where it cannot be decoded."""
    flags = cv2.IMREAD_GRAYSCALE if mode == "grey" else cv2.IMREAD_COLOR
    image = cv2.imread(str(path), flags)
    if image is None:
        raise ValueError(f"{path}: cannot be decoded as an image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB) if mode == "rgb" else image


def upstream_status(*docs: dict) -> str:
    """``"ok"``, or the first failure among stage files' contents as ``"<stage>: <reason>"``."""
    for doc in docs:
        status = doc.get("status", "ok")
        if status != "ok":
            return status if ":" in status else f"{doc.get('stage', 'upstream')}: {status}"
    return "ok"
