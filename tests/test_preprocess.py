"""Preprocessing: crop, overlay detection where the dive gives no mask, Telea inpainting."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from poseidon.reconstruct.preprocess import apply_crop, detect_overlay, inpaint, preprocess_images


def moving_clip(n=12, shape=(180, 240), hud=True, seed=0):
    """A textured scene panning under a fixed HUD; returns frames, clean frames, HUD mask."""
    rng = np.random.default_rng(seed)
    big = cv2.resize(
        rng.integers(0, 200, (shape[0] // 3, shape[1], 3), dtype=np.uint8),
        (shape[1] * 3, shape[0]),
        interpolation=cv2.INTER_LINEAR,
    )
    big = cv2.GaussianBlur(big, (0, 0), 1.0)
    frames, clean = [], []
    hud_mask = np.zeros(shape, np.uint8)
    for k in range(n):
        scene = np.ascontiguousarray(big[:, 9 * k : 9 * k + shape[1]])
        im = scene.copy()
        if hud:
            text = f"DEPTH {890 + k}m  HDG 1{k:02d}"
            for canvas, colour in ((im, (255, 255, 255)), (hud_mask, 255)):
                cv2.putText(canvas, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1)
                cv2.rectangle(canvas, (100, 120), (140, 160), colour, 1)
        frames.append(im)
        clean.append(scene)
    return frames, clean, hud_mask > 0


def test_detected_overlay_covers_the_hud_and_little_else():
    frames, _, hud = moving_clip()
    mask, info = detect_overlay(frames)
    static = cv2.dilate(hud.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    # the box and the fixed letters are always there; changing digits most of the time
    assert (mask & hud).sum() / hud.sum() > 0.85
    far = ~cv2.dilate(static.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert (mask & far).mean() < 0.005
    assert info["scene_motion"] > 4 and len(info["boxes"]) >= 2


def test_no_overlay_detected_in_a_clean_clip():
    frames, _, _ = moving_clip(hud=False)
    mask, _ = detect_overlay(frames)
    assert mask.mean() < 0.005


def test_static_scene_is_not_taken_for_an_overlay():
    frames = [np.full((60, 80, 3), 40, np.uint8)] * 5
    mask, info = detect_overlay(frames)
    assert not mask.any() and "does not move" in info["skipped"]


def test_inpainting_removes_the_hud():
    frames, clean, hud = moving_clip()
    before = np.abs(frames[0].astype(float) - clean[0])[hud].mean()
    out = inpaint(frames[0], hud, radius=3, dilate_px=1)
    after = np.abs(out.astype(float) - clean[0])[hud].mean()
    assert before > 60 and after < 0.35 * before


@pytest.mark.parametrize("threads", [1, 2])
def test_preprocess_crops_and_uses_the_dive_mask(tmp_path, threads):
    frames, clean, hud = moving_clip(n=4)
    raw = tmp_path / "raw"
    raw.mkdir()
    for k, im in enumerate(frames):
        cv2.imwrite(str(raw / f"{k:06d}.png"), im)
    mask_path = tmp_path / "overlay.png"
    cv2.imwrite(str(mask_path), hud.astype(np.uint8) * 255)
    crop = [0, 0, 200, 170]
    report, mask = preprocess_images(raw, tmp_path / "out", mask_path, crop, threads=threads)
    assert mask.shape == (170, 200) and report["overlay"]["source"] == str(mask_path)
    cropped_hud = apply_crop(hud, crop)
    # Every frame is written under its own name (the scene pans: another frame's is far off).
    for k in range(4):
        out = cv2.imread(str(tmp_path / "out" / f"{k:06d}.png"))
        assert out.shape == (170, 200, 3)
        ref = apply_crop(clean[k], crop).astype(float)
        before = np.abs(apply_crop(frames[k], crop) - ref)[cropped_hud].mean()
        assert np.abs(out - ref)[cropped_hud].mean() < 0.4 * before
        assert np.abs(out - ref)[~cropped_hud].mean() < 3.0


def test_overlay_mask_of_the_wrong_size_is_refused(tmp_path):
    frames, _, _ = moving_clip(n=3)
    raw = tmp_path / "raw"
    raw.mkdir()
    for k, im in enumerate(frames):
        cv2.imwrite(str(raw / f"{k:06d}.png"), im)
    mask_path = tmp_path / "overlay.png"
    cv2.imwrite(str(mask_path), np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="overlay.png: overlay mask is 10x10"):
        preprocess_images(raw, tmp_path / "out", mask_path)
