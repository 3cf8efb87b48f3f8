"""Procedural noise: periodic fractal fields for tiling textures, smooth noise at any points.

Both are seeded by a numpy Generator, so a scene drawn from a seed is drawn again the same.
"""

from __future__ import annotations

import numpy as np
import scipy.fft
from scipy.ndimage import map_coordinates


def fractal_tile(
    rng: np.random.Generator,
    size: int,
    beta: float | None = None,
    min_cycles: float = 1.0,
    octaves: list[tuple[float, float]] | None = None,
) -> np.ndarray:
    """(size, size) float32 periodic field, zero mean, unit std, power spectrum 1/f^beta.

    Filtering white noise in the Fourier domain makes the field periodic, so a texture built
    from it tiles without seams; ``beta`` near 2 gives blotches, near 0 fine grain. A sum of
    independent fields ``sum(amp * field(beta))`` is drawn in one transform by giving
    ``octaves`` as (amp, beta) pairs; its std is then that of the sum, not 1.
    """
    terms = octaves if octaves is not None else [(1.0, beta)]
    white = rng.standard_normal((size, size)).astype(np.float32)
    spectrum = scipy.fft.rfft2(white)
    fy = np.fft.fftfreq(size)[:, None] * size
    fx = np.fft.rfftfreq(size)[None, :] * size
    f = np.hypot(fx, fy).astype(np.float32)
    keep = f >= min_cycles
    power = np.zeros_like(f)
    n_keep = keep.sum()
    for amp, b in terms:
        band = np.zeros_like(f)
        band[keep] = f[keep] ** (-b)
        power += amp**2 * band / (band.sum() / n_keep)
    field = scipy.fft.irfft2(spectrum * np.sqrt(power), s=(size, size)).astype(np.float32)
    field -= field.mean()
    if octaves is None:
        field /= field.std() + 1e-12
    else:
        field *= np.sqrt(sum(a * a for a, _ in terms)) / (field.std() + 1e-12)
    return field


def smooth_noise(
    rng: np.random.Generator,
    points: np.ndarray,
    cell: float,
    octaves: int = 1,
    gain: float = 0.5,
) -> np.ndarray:
    """Smooth noise in [0, 1] at (N, d) ``points`` (meters), features about ``cell`` apart.

    Random values on a lattice of spacing ``cell`` are interpolated by cubic splines; each
    further octave halves the spacing and scales the amplitude by ``gain``.
    """
    pts = np.asarray(points, dtype=float)
    lo = pts.min(axis=0)
    total = np.zeros(len(pts))
    norm = 0.0
    amp = 1.0
    for k in range(octaves):
        step = cell / 2.0**k
        coords = (pts - lo) / step + 2.0
        shape = tuple(int(n) + 5 for n in np.ceil(coords.max(axis=0)))
        lattice = rng.random(shape)
        # Unfiltered cubic B-splines: smooth, and no costly prefilter over the lattice.
        total += amp * map_coordinates(lattice, coords.T, order=3, mode="nearest", prefilter=False)
        norm += amp
        amp *= gain
    out = total / norm
    lo_q, hi_q = np.percentile(out, [1, 99]) if len(out) > 100 else (out.min(), out.max())
    return np.clip((out - lo_q) / max(hi_q - lo_q, 1e-9), 0.0, 1.0)
