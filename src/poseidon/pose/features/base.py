"""The interface every patch-feature backend implements (FoundPose-style 14x14 patches).

A backend turns square crops into one descriptor per patch of a regular grid, so templates and
queries are described the same way and the rest of the pipeline (PCA, visual words, matching)
never knows which backend produced them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from poseidon.core.registry import Backend

PATCH_SIZE = 14
"""Side in pixels of one patch (DINOv2's ViT-*/14 token); crops are multiples of it."""


class FeatureExtractor(Backend, ABC):
    """Dense patch descriptors of square RGB crops; ``default_conf`` holds every option of
    the backend (the config's ``templates.<backend>`` block)."""

    stage: ClassVar[str] = "templates"
    key_exclude: ClassVar[tuple[str, ...]] = ()
    """Options that do not change the descriptors (device, batch size): not in the key."""

    @property
    @abstractmethod
    def dim(self) -> int:
        """Length of one patch descriptor."""

    @abstractmethod
    def _describe(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """(B, S, S, 3) uint8 RGB and (B, S, S) bool -> (B, S/14, S/14, dim) float32."""

    def describe(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """Patch descriptors (B, S/14, S/14, dim) float32 of B square RGB crops of side S.

        ``masks`` (B, S, S) mark the object; a backend may use them (the offline one does) or
        ignore them (DINOv2 sees the whole crop, as in FoundPose).
        """
        images = np.asarray(images)
        masks = np.asarray(masks, dtype=bool)
        if images.ndim == 3:
            images, masks = images[None], masks[None]
        b, h, w = images.shape[:3]
        if images.shape != (b, h, w, 3) or images.dtype != np.uint8:
            raise ValueError(
                f"expected (B, S, S, 3) uint8 crops, got {images.shape} {images.dtype}"
            )
        if h != w or h % PATCH_SIZE:
            raise ValueError(
                f"crops must be square with a side divisible by {PATCH_SIZE}, got {h}x{w}"
            )
        if masks.shape != (b, h, w):
            raise ValueError(f"masks must have shape {(b, h, w)}, got {masks.shape}")
        out = self._describe(images, masks)
        g = h // PATCH_SIZE
        if out.shape != (b, g, g, self.dim):
            raise RuntimeError(
                f"backend '{self.name}' returned {out.shape}, not {(b, g, g, self.dim)}"
            )
        return out.astype(np.float32, copy=False)

    def check(self) -> None:
        """Raise now if the backend cannot run (e.g. weights missing); default: it can."""
        return None

    def describe_params(self) -> dict:
        """What identifies this backend's descriptors (part of the template key)."""
        return {k: v for k, v in self.conf.items() if k not in self.key_exclude}
