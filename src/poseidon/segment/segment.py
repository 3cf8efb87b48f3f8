"""The segment stage (paper 3.6): one object mask per frame, from a backend picked by name.

Each backend is a :class:`~poseidon.segment.base.Segmenter` subclass in its own module of
``poseidon.segment.backends`` with its entry in ``BACKENDS``: a new backend is a new file and
a line. :func:`segment_frames` runs one, takes the convex hull of every mask, and writes
``masks/<stem>.png`` (0/255) and ``masks.json``; frames without a mask are listed, with why.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from poseidon.core.config import deep_merge
from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.core.registry import Backends
from poseidon.segment.base import FrameMask, Segmenter, SegmentInputs
from poseidon.segment.hull import box_of, convex_hull
from poseidon.segment.sheet import masks_sheet

BACKENDS = Backends(
    "segment",
    {
        "grounded_sam": "poseidon.segment.backends.grounded_sam:GroundedSam",
        "provided": "poseidon.segment.backends.provided:Provided",
        "geometric": "poseidon.segment.backends.geometric:Geometric",
    },
)

default_conf = {"backend": "geometric", "hull": True, "overrides": {}}
"""Stage settings besides each backend's own block (``segment.<backend>`` in the config)."""


def backend_class(name: str) -> type[Segmenter]:
    """The backend called ``name``; ValueError naming the known ones otherwise."""
    return BACKENDS.get(name)


def load_segmenter(name: str, conf: Mapping | None = None) -> Segmenter:
    """An instance of backend ``name`` configured by ``conf`` (its block of the config)."""
    return BACKENDS.make(name, conf)


def object_conf(section: Mapping, dive: str, obj: str) -> dict:
    """The segment settings of one object: ``backend``, ``hull`` and the backend's block.

    ``section`` is the config's ``segment:``; its ``overrides`` may hold settings for a dive
    (key: the dive's name) and for an object (key ``<dive>/<object>``), merged in that order.
    Only the chosen backend's block is kept, so that changing another's settings reruns nothing.
    """
    conf = deep_merge(default_conf, section)
    overrides = conf.pop("overrides") or {}
    for key in (dive, f"{dive}/{obj}"):
        conf = deep_merge(conf, overrides.get(key) or {})
    name = conf["backend"]
    backend_class(name)
    return {"backend": name, "hull": bool(conf["hull"]), name: conf.get(name) or {}}


def _write_mask(path: Path, mask: np.ndarray) -> None:
    if not cv2.imwrite(str(path), mask.astype(np.uint8) * 255):
        raise OSError(f"{path}: cannot write mask")


def upstream_inputs_status(inputs: SegmentInputs) -> str:
    """``"ok"``, or the failure recorded in the cameras.json or dense.json the backend reads."""
    docs = [read_json(p) for p in (inputs.cameras, inputs.dense_report) if p is not None]
    return upstream_status(*docs)


def segment_frames(conf: Mapping, inputs: SegmentInputs, masks_dir: Path, report: Path) -> Path:
    """Segment every frame of ``inputs`` as ``conf`` (see :func:`object_conf`) says.

    Writes ``masks_dir/<stem>.png`` for each frame with a mask and ``report`` (masks.json):
    per frame the backend, box, score, area and mask file, or why there is none; the stems
    without a mask under ``missing``. Returns ``report``. When the backend finds nothing
    (or its cameras.json or dense.json records a failure) every frame is listed without a mask and
    ``status`` says why, so the object's later stages report it instead of stopping the dive.
    """
    name = conf["backend"]
    segmenter = load_segmenter(name, conf.get(name))
    segmenter.check(inputs)
    start = time.perf_counter()
    status = upstream_inputs_status(inputs)
    if status == "ok" and not inputs.images:
        status = "segment: no frames to segment"
    if status == "ok":
        try:
            results = segmenter.segment(inputs)
        except (ValueError, RuntimeError) as exc:  # e.g. nothing stands above the floor
            status = f"segment: {exc}"
    if status != "ok":
        print(f"segment failed: {status}", file=sys.stderr)
        results = {stem: FrameMask(None, reason=status) for stem in inputs.images}
    seconds = time.perf_counter() - start
    absent = sorted(set(inputs.images) - set(results))
    if absent:
        raise RuntimeError(f"segment backend '{name}' returned no result for {absent[:5]}")
    masks_dir = Path(masks_dir)
    masks_dir.mkdir(parents=True, exist_ok=True)
    frames, missing = {}, []
    for stem in sorted(inputs.images):
        res: FrameMask = results[stem]
        mask = res.mask
        if mask is not None and conf.get("hull", True):
            mask = convex_hull(mask)
        row = {"backend": name, "mask": None, "box": res.box, "score": res.score, "area": 0}
        if mask is None or not mask.any():
            missing.append(stem)
            row["reason"] = res.reason or "empty mask"
        else:
            _write_mask(masks_dir / f"{stem}.png", mask)
            row.update(mask=f"{stem}.png", area=int(mask.sum()))
            row["box"] = res.box if res.box is not None else box_of(mask)
            row["height"], row["width"] = mask.shape
        frames[stem] = row
    n = len(frames)
    per_frame = seconds / max(n, 1)
    print(
        f"segment ({name}): {n - len(missing)} of {n} frames masked, {per_frame:.3f} s per frame",
        file=sys.stderr,
    )
    return write_json(
        report,
        {
            "units": "px",
            "stage": "segment",
            "status": status,
            "backend": name,
            "hull": bool(conf.get("hull", True)),
            "conf": segmenter.conf,
            "info": segmenter.info,
            "n_frames": n,
            "n_masks": n - len(missing),
            "seconds_per_frame": round(per_frame, 4),
            "frames": frames,
            "missing": missing,
        },
    )


def run(
    *,
    images: Path,
    masks: Path,
    report: Path,
    qa: Path,
    conf: Mapping,
    cameras: Path | None = None,
    dense: Path | None = None,
    dense_report: Path | None = None,
    dive_masks: list[str] = (),
    prompt: str | None = None,
    crop: list[int] | None = None,
) -> Path:
    """The segment stage: masks of the (undistorted) frames of ``images`` into ``masks``,
    masks.json to ``report`` (returned) and the QA sheet to ``qa``. ``conf`` is the object's
    (see :func:`object_conf`); the other inputs are what its backend requires."""
    inputs = SegmentInputs.from_files(
        images,
        prompt=prompt,
        masks=dive_masks,
        crop=crop,
        cameras=cameras,
        dense=dense,
        dense_report=dense_report,
    )
    segment_frames(conf, inputs, masks, report)
    masks_sheet(inputs.images, read_json(report), masks, qa)
    return Path(report)
