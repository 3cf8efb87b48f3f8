"""The sfm stage's pair schedule: neighbours in time plus loop partners found by retrieval."""

import numpy as np
import pytest

from poseidon.reconstruct import pairs


def _out_and_back(n_frames: int, seed: int) -> tuple[list[np.ndarray], np.ndarray]:
    """SIFT-like descriptors of a clip that flies out along a strip of seafloor and back:
    frame i sees the place of frame n - 1 - i. Each place has texture of its own that fades
    into its neighbours', and 60 % of every frame's features come from sediment that looks
    the same everywhere (the hard case: most of a deep-sea frame is alike)."""
    rng = np.random.default_rng(seed)
    half = n_frames // 2
    protos = rng.gamma(0.6, 40.0, (half + 4, 80, 128))
    sediment = rng.gamma(0.6, 40.0, (400, 128))
    place = np.array([min(i, n_frames - 1 - i) for i in range(n_frames)])
    frames = []
    for p in place:
        own = rng.integers(0, 80, 160)
        near = np.clip(p + rng.integers(-1, 2, 160), 0, half + 3)
        common = sediment[rng.integers(0, 400, 480)]
        f = np.concatenate([protos[near, own], common])
        f = f + rng.normal(0.0, 8.0, f.shape)
        frames.append(np.clip(f, 0, 255).astype(np.uint8))
    return frames, place


@pytest.mark.parametrize("seed", [0, 1])
def test_retrieval_finds_where_the_clip_comes_back(seed):
    n, overlap, loops = 40, 6, 3
    frames, place = _out_and_back(n, seed)
    vec = pairs.word_vectors(frames, 1024, seed)
    sched = set(pairs.schedule(vec @ vec.T, overlap, loops))
    assert all((i, j) in sched for i in range(n) for j in range(i + 1, min(i + overlap, n - 1) + 1))
    assert len(sched) <= n * (overlap + loops)
    # Each frame far enough from the turn must be paired with a frame of the way back that
    # sees its own place (within one place): retrieval, not chance. Pairs chosen at random
    # outside the window would hit such a frame for about 3 x 3 / 27 of the frames.
    hits = []
    for i in range(n):
        partner = n - 1 - i
        if abs(partner - i) <= overlap + 2:
            continue
        mates = {j for a, b in sched for j in (a, b) if i in (a, b) and abs(j - i) > overlap}
        hits.append(any(abs(int(place[j]) - int(place[i])) <= 1 for j in mates))
    assert len(hits) >= 20
    assert np.mean(hits) >= 0.9, np.mean(hits)


def test_a_short_clip_gets_every_pair_and_no_pair_twice():
    frames, _ = _out_and_back(12, 2)
    vec = pairs.word_vectors(frames, 32, 0)
    sched = pairs.schedule(vec @ vec.T, 6, 5)
    assert sched == [(i, j) for i in range(12) for j in range(i + 1, 12)]


def test_the_match_list_names_database_images(tmp_path):
    import pycolmap

    db_path = tmp_path / "database.db"
    frames, _ = _out_and_back(16, 3)
    db = pycolmap.Database.open(db_path)
    try:
        camera = pycolmap.Camera.create_from_model_name(1, "SIMPLE_PINHOLE", 100.0, 64, 48)
        cam = db.write_camera(camera)
        for k, desc in enumerate(frames):
            image_id = db.write_image(pycolmap.Image(name=f"{k + 1:06d}.png", camera_id=cam))
            kps = np.zeros((len(desc), 4), np.float32)
            db.write_keypoints(image_id, kps)
            sift = pycolmap.FeatureDescriptors(pycolmap.FeatureExtractorType.SIFT, desc)
            db.write_descriptors(image_id, sift)
    finally:
        db.close()
    n = pairs.write_pairs(tmp_path / "pairs.txt", db_path, 3, 2, 32, 0)
    lines = (tmp_path / "pairs.txt").read_text().splitlines()
    assert len(lines) == n
    assert lines[0] == "000001.png 000002.png"
    names = {f"{k + 1:06d}.png" for k in range(16)}
    assert all(a in names and b in names and a < b for a, b in (ln.split() for ln in lines))
    assert 3 * 15 - 3 < n <= 16 * (3 + 2)
