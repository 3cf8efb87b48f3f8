"""Which image pairs the sfm stage matches: neighbours in time plus loop partners by retrieval.

Matching every pair costs n^2 / 2 two-view matches, and on a 40-frame clip that is most of
the stage. Neighbours in time alone miss the frames where the ROV comes back past the object,
which tie the loop and pin the focal length. So each frame is matched with its next
``overlap`` frames and with the ``loop_pairs`` frames outside that window whose appearance is
most alike: a bag of visual words (a vocabulary clustered from the clip's own SIFT
descriptors, since no vocabulary file can be had offline), tf-idf weighted, cosine
similarity. The pairs grow as n (overlap + loop_pairs), not n^2; a clip short enough has
every pair.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap
from scipy import sparse

SAMPLE_PER_IMAGE = 600
"""Descriptors of each image that the vocabulary is clustered from (all where fewer)."""


def read_descriptors(database: Path) -> tuple[list[str], list[np.ndarray]]:
    """Image names and SIFT descriptors (uint8, n x 128) of the database, in image-id order."""
    db = pycolmap.Database.open(database)
    try:
        images = sorted(db.read_all_images(), key=lambda im: im.image_id)
        descriptors = [np.asarray(db.read_descriptors(im.image_id).data) for im in images]
    finally:
        db.close()
    return [im.name for im in images], descriptors


def _root_sift(desc: np.ndarray) -> np.ndarray:
    """RootSIFT (L1-normalise, square root): Euclidean distance then compares like Hellinger's,
    which clusters SIFT better than the raw histogram."""
    d = desc.astype(np.float32)
    return np.sqrt(d / np.maximum(d.sum(axis=1, keepdims=True), 1e-9))


def _nearest(feats: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of each row's nearest centre (one matrix product: fast on any BLAS)."""
    return np.argmin((centres**2).sum(axis=1)[None, :] - 2.0 * feats @ centres.T, axis=1)


def vocabulary(sample: np.ndarray, words: int, seed: int, iterations: int = 10) -> np.ndarray:
    """``words`` k-means centres of ``sample`` (Lloyd's iterations from a seeded draw of the
    sample; an emptied centre keeps its place)."""
    rng = np.random.default_rng(seed)
    sample = np.asarray(sample, np.float32)
    centres = sample[rng.choice(len(sample), words, replace=False)]
    ones = np.ones(len(sample), np.float32)
    rows = np.arange(len(sample))
    for _ in range(iterations):
        label = _nearest(sample, centres)
        count = np.bincount(label, minlength=words)
        sums = sparse.csr_matrix((ones, (label, rows)), shape=(words, len(sample))) @ sample
        kept = count > 0
        centres[kept] = sums[kept] / count[kept, None]
    return centres


def word_vectors(descriptors: list[np.ndarray], words: int, seed: int) -> np.ndarray:
    """One tf-idf bag-of-words vector per image (rows L2-normalised), over a vocabulary of
    ``words`` k-means centres of a sample of the images' own descriptors."""
    rng = np.random.default_rng(seed)
    feats = [_root_sift(d) for d in descriptors]
    keep = [rng.choice(len(f), min(len(f), SAMPLE_PER_IMAGE), replace=False) for f in feats]
    sample = np.concatenate([f[k] for f, k in zip(feats, keep, strict=True)])
    k = int(min(words, len(sample) // 4))
    if k < 2:
        return np.zeros((len(feats), 1))
    centres = vocabulary(sample, k, seed)
    counts = np.zeros((len(feats), k))
    for i, f in enumerate(feats):
        if len(f):
            counts[i] = np.bincount(_nearest(f, centres), minlength=k)
    idf = np.log(len(feats) / np.maximum((counts > 0).sum(axis=0), 1))
    tf = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
    vec = tf * idf
    return vec / np.maximum(np.linalg.norm(vec, axis=1, keepdims=True), 1e-12)


def schedule(similarity: np.ndarray, overlap: int, loop_pairs: int) -> list[tuple[int, int]]:
    """Pairs ``(i, j)``, ``i < j``, of images in time order: every ``j - i <= overlap``, and for
    each image its ``loop_pairs`` most similar images further apart in time."""
    n = len(similarity)
    pairs = {(i, j) for i in range(n) for j in range(i + 1, min(i + overlap, n - 1) + 1)}
    for i in range(n):
        far = [j for j in np.argsort(-similarity[i], kind="stable") if abs(int(j) - i) > overlap]
        pairs.update((min(i, int(j)), max(i, int(j))) for j in far[:loop_pairs])
    return sorted(pairs)


def write_pairs(path: Path, database: Path, overlap: int, loop_pairs: int, words: int,
                seed: int) -> int:  # fmt: skip
    """The match list of the database's images (``name1 name2`` per line) for
    ``pycolmap.match_image_pairs``; the number of pairs."""
    names, descriptors = read_descriptors(database)
    vec = word_vectors(descriptors, words, seed)
    pairs = schedule(vec @ vec.T, overlap, loop_pairs)
    Path(path).write_text("".join(f"{names[i]} {names[j]}\n" for i, j in pairs))
    return len(pairs)
