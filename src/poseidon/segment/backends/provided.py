"""The ``provided`` backend: the dive's own masks (e.g. from a labelling tool), checked.

Masks sit in the dive's ``masks/`` with the frame's stem, at the raw frame size (nonzero =
object). They are cropped as the frames were, then undistorted with them (cameras.json's
lens); a frame without a mask, or with an empty one, is missing, not dropped; a mask whose size
fits neither the raw nor the cropped frame is an error naming the file.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from poseidon.core.io import read_json
from poseidon.reconstruct.preprocess import apply_crop
from poseidon.reconstruct.undistort import undistort_mask
from poseidon.segment.base import FrameMask, Segmenter, SegmentInputs
from poseidon.segment.hull import box_of


def _image_size(path: Path) -> tuple[int, int]:
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{path}: cannot be decoded as an image")
    return image.shape[:2]


def read_mask(path: Path, shape: tuple[int, int], crop: list[int] | None) -> np.ndarray:
    """Bool mask of ``path`` matching a frame of ``shape`` (H, W), cropped like the frames."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise ValueError(f"{path}: cannot be decoded as an image")
    mask = raw.reshape(raw.shape[0], raw.shape[1], -1).max(axis=2) > 0
    if crop and mask.shape != shape:
        try:
            mask = apply_crop(mask, crop)
        except ValueError:  # the crop does not fit: reported below as a size mismatch
            pass
    if mask.shape != shape:
        raise ValueError(
            f"{path}: mask is {raw.shape[1]}x{raw.shape[0]}"
            f"{' (before the crop ' + str(crop) + ')' if crop else ''}, "
            f"its frame is {shape[1]}x{shape[0]}"
        )
    return mask


class Provided(Segmenter):
    """Masks given with the dive, one per frame stem."""

    name = "provided"
    default_conf = {}
    requires = ("masks",)

    def segment(self, inputs: SegmentInputs) -> dict[str, FrameMask]:
        out = {}
        camera = read_json(inputs.cameras).get("camera") if inputs.cameras else None
        for stem, image in inputs.images.items():
            path = inputs.masks.get(stem)
            if path is None:
                out[stem] = FrameMask(None, reason="no mask with this stem in the dive's masks/")
                continue
            if camera:
                raw = camera["raw"]
                mask = read_mask(Path(path), (raw["height"], raw["width"]), inputs.crop)
                mask = undistort_mask(mask, camera)
            else:
                mask = read_mask(Path(path), _image_size(image), inputs.crop)
            if not mask.any():
                out[stem] = FrameMask(None, reason=f"{path}: mask is empty")
                continue
            out[stem] = FrameMask(mask, box=box_of(mask), score=1.0)
        return out
