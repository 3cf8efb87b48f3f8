"""The segmenter interface: every backend of the segment stage is one subclass in its own file.

A backend turns the object's frames (and whatever else it ``requires``) into one
:class:`FrameMask` per frame: a mask, or none with the reason. Writing the masks, the convex
hull and ``masks.json`` are the stage's, not the backend's (see ``poseidon.segment.segment``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from poseidon.core.registry import Backend
from poseidon.inputs.cad import DEFAULT_PROMPT

INPUTS = ("prompt", "masks", "cameras", "dense")
"""What a backend may require beyond the frames (fields of :class:`SegmentInputs`)."""
SUFFIXES = {".png", ".jpg", ".jpeg"}


@dataclass
class FrameMask:
    """One frame's result: a bool (H, W) mask, or None with ``reason``.

    ``box`` is ``[x0, y0, x1, y1]`` in pixel edges; ``score`` is the backend's confidence in
    [0, 1] (detector score, fraction of the object in view, 1 for a given mask).
    """

    mask: np.ndarray | None
    box: list[float] | None = None
    score: float | None = None
    reason: str | None = None


@dataclass
class SegmentInputs:
    """What the stage hands a backend: frames by stem and the inputs it may require.

    ``masks`` are the dive's own masks by stem (raw frame size; ``crop`` is the dive's crop,
    applied to the frames before this stage); ``cameras`` is cameras.json and ``dense`` the
    dense cloud (PLY), both in COLMAP's unscaled frame, with its ``dense_report`` (dense.json).
    """

    images: dict[str, Path]
    prompt: str = DEFAULT_PROMPT
    masks: dict[str, Path] = field(default_factory=dict)
    crop: list[int] | None = None
    cameras: Path | None = None
    dense: Path | None = None
    dense_report: Path | None = None

    @classmethod
    def from_files(
        cls,
        images_dir: str | Path,
        prompt: str | None = None,
        masks: list[str | Path] = (),
        crop: list[int] | None = None,
        cameras: str | Path | None = None,
        dense: str | Path | None = None,
        dense_report: str | Path | None = None,
    ) -> SegmentInputs:
        """Inputs from the stage's files: the frames of ``images_dir`` (none where sfm failed
        and nothing was undistorted), the dive's mask files."""
        folder = Path(images_dir)
        images = {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in SUFFIXES}
        return cls(
            images=images,
            prompt=prompt or DEFAULT_PROMPT,
            masks={Path(p).stem: Path(p) for p in masks},
            crop=crop,
            cameras=Path(cameras) if cameras else None,
            dense=Path(dense) if dense else None,
            dense_report=Path(dense_report) if dense_report else None,
        )


class Segmenter(Backend, ABC):
    """A segmentation backend, named by ``name`` in the config and configured by ``conf``
    (its ``default_conf`` lists every key it takes). ``requires`` names the inputs beyond
    the frames; the workflow adds the matching files (and so the DAG edges) from it.
    ``info`` is what a run found worth recording (written to masks.json).
    """

    stage: ClassVar[str] = "segment"
    requires: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        unknown = set(cls.requires) - set(INPUTS)
        if unknown:
            raise TypeError(f"{cls.__name__}.requires: {sorted(unknown)} not among {INPUTS}")

    def check(self, inputs: SegmentInputs | None = None) -> None:
        """Raise before any heavy work if the backend cannot run: a required input is not
        given (when ``inputs`` are), or, in subclasses, e.g. the weights are missing."""
        if inputs is None:
            return
        absent = [need for need in self.requires if not getattr(inputs, need)]
        if absent:
            raise ValueError(f"segment backend '{self.name}' needs {', '.join(absent)}")

    @abstractmethod
    def segment(self, inputs: SegmentInputs) -> dict[str, FrameMask]:
        """One FrameMask per stem of ``inputs.images``."""
