"""Agreement of an estimated mask with the true one (the paper's Dice, section 3.6)."""

from __future__ import annotations

import numpy as np


def dice(mask_est: np.ndarray, mask_gt: np.ndarray) -> float:
    """Dice coefficient 2|A∩B| / (|A| + |B|) of two (H, W) masks; 1 when both are empty."""
    a = np.asarray(mask_est) != 0
    b = np.asarray(mask_gt) != 0
    total = int(a.sum() + b.sum())
    return 1.0 if total == 0 else 2.0 * float(np.logical_and(a, b).sum()) / total
