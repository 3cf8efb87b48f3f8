"""Template retrieval as in FoundPose: PCA of patch descriptors, a visual-word vocabulary by
k-means, and tf-idf bag-of-words descriptors compared by cosine similarity.

References: Ornek et al. 2024 (FoundPose), section 3.2; Torii et al. 2013 ("Visual place
recognition with repetitive structures") for the tf-idf weighting.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def nearest(x: np.ndarray, refs: np.ndarray, k: int = 1, chunk: int = 8192):
    """Indices (M, k) and squared L2 distances (M, k) of the ``k`` nearest rows of ``refs``.

    Brute force in chunks: exact, and faster than a tree for a few thousand references in
    hundreds of dimensions.
    """
    x = np.asarray(x, np.float32)
    refs = np.asarray(refs, np.float32)
    k = min(k, len(refs))
    rn = (refs**2).sum(axis=1)
    ids = np.empty((len(x), k), np.int64)
    d2 = np.empty((len(x), k), np.float32)
    for i in range(0, len(x), chunk):
        xb = x[i : i + chunk]
        d = (xb**2).sum(axis=1)[:, None] - 2.0 * xb @ refs.T + rn[None, :]
        if k == 1:
            top = d.argmin(axis=1)[:, None]
        else:
            top = np.argpartition(d, k - 1, axis=1)[:, :k]
            top = np.take_along_axis(top, np.argsort(np.take_along_axis(d, top, 1), 1), 1)
        ids[i : i + chunk] = top
        d2[i : i + chunk] = np.maximum(np.take_along_axis(d, top, 1), 0.0)
    return ids, d2


@dataclass
class Pca:
    """Linear projection ``(x - mean) @ components.T`` to ``len(components)`` dimensions."""

    mean: np.ndarray
    components: np.ndarray

    def transform(self, x: np.ndarray) -> np.ndarray:
        return ((np.asarray(x, np.float32) - self.mean) @ self.components.T).astype(np.float32)


def fit_pca(x: np.ndarray, n_components: int) -> Pca:
    """PCA of (N, D) descriptors to ``min(n_components, D, N)`` dimensions (no whitening, so
    distances keep their meaning for nearest-neighbour matching)."""
    x = np.asarray(x, np.float64)
    mean = x.mean(axis=0)
    cov = np.cov(x - mean, rowvar=False)
    vals, vecs = np.linalg.eigh(np.atleast_2d(cov))
    order = np.argsort(vals)[::-1][: min(n_components, x.shape[1], len(x))]
    components = vecs[:, order].T
    # Fix the sign of each axis so the same data gives the same projection.
    signs = np.sign(components[np.arange(len(components)), np.abs(components).argmax(axis=1)])
    return Pca(mean.astype(np.float32), (components * signs[:, None]).astype(np.float32))


def fit_vocabulary(
    x: np.ndarray, n_words: int, seed: int = 0, max_samples: int = 50_000, n_iter: int = 15
) -> np.ndarray:
    """(n_words, D) visual words: Lloyd's k-means on a random subset of the descriptors.

    Seeded with distinct random descriptors; a word left empty is moved to the descriptor
    farthest from its word. Deterministic for a given ``seed``.
    """
    x = np.asarray(x, np.float32)
    rng = np.random.default_rng(seed)
    if len(x) > max_samples:
        x = x[rng.choice(len(x), max_samples, replace=False)]
    n_words = min(n_words, len(x))
    words = x[rng.choice(len(x), n_words, replace=False)].copy()
    for _ in range(n_iter):
        ids, d2 = nearest(x, words)
        ids = ids[:, 0]
        counts = np.bincount(ids, minlength=n_words)
        sums = np.zeros_like(words, dtype=np.float64)
        np.add.at(sums, ids, x)
        filled = counts > 0
        words[filled] = (sums[filled] / counts[filled, None]).astype(np.float32)
        empty = np.flatnonzero(~filled)
        if len(empty):
            far = np.argsort(-d2[:, 0])[: len(empty)]
            words[empty] = x[far]
    return words


@dataclass
class TfIdf:
    """Visual words, their inverse document frequencies and one tf-idf vector per template.

    Each descriptor votes for its ``k`` nearest words with equal weight (FoundPose's default,
    hard assignment to 3 words); tf is the votes over the number of descriptors; idf is
    ``log(N / N_i)`` with ``N_i`` the number of templates whose descriptors' nearest word is i.
    """

    words: np.ndarray
    idf: np.ndarray
    templates: np.ndarray
    k: int = 3

    def describe(self, x: np.ndarray) -> np.ndarray:
        """tf-idf vector (n_words,) of one image's (M, D) descriptors."""
        return _tfidf(nearest(x, self.words, self.k)[0], self.idf)

    def query(self, x: np.ndarray, top_n: int) -> tuple[np.ndarray, np.ndarray]:
        """Ids and cosine similarities of the ``top_n`` templates most like descriptors ``x``."""
        q = self.describe(x)
        scores = (
            self.templates
            @ q
            / np.maximum(np.linalg.norm(self.templates, axis=1) * np.linalg.norm(q), 1e-12)
        )
        top = np.argsort(-scores, kind="stable")[:top_n]
        return top, scores[top]


def _tfidf(word_ids: np.ndarray, idf: np.ndarray) -> np.ndarray:
    """FoundPose's tf-idf: each descriptor's k votes weigh 1/sqrt(k), over the count."""
    k = word_ids.shape[1]
    tf = np.bincount(word_ids.ravel(), minlength=len(idf)) / (np.sqrt(k) * len(word_ids))
    return (tf * idf).astype(np.float32)


def build_tfidf(
    x: np.ndarray, template_ids: np.ndarray, n_templates: int, words: np.ndarray, k: int = 3
) -> TfIdf:
    """The tf-idf index of templates whose descriptors ``x`` (M, D) belong to ``template_ids``."""
    ids = nearest(x, words, k)[0]
    present = np.zeros((n_templates, len(words)), bool)
    present[template_ids, ids[:, 0]] = True
    idf = np.log(n_templates / np.maximum(present.sum(axis=0), 1)).astype(np.float32)
    descs = np.zeros((n_templates, len(words)), np.float32)
    order = np.argsort(template_ids, kind="stable")
    bounds = np.searchsorted(template_ids[order], np.arange(n_templates + 1))
    for t in range(n_templates):
        rows = order[bounds[t] : bounds[t + 1]]
        if len(rows):
            descs[t] = _tfidf(ids[rows], idf)
    return TfIdf(words, idf, descs, k)
