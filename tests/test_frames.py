"""The frames stage: sampling times, blur rejection, nav interpolation."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from poseidon.reconstruct.frames import extract_frames, sharpness


def texture(seed: int, shape=(120, 160)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (shape[0] // 4, shape[1] // 4, 3), dtype=np.uint8)
    return cv2.resize(small, shape[::-1], interpolation=cv2.INTER_NEAREST)


def manifest_for(folder: Path, frames: list[Path], nav: Path | None = None) -> dict:
    return {
        "object_id": "o1",
        "folder": str(folder),
        "source": "frames",
        "frames": [str(p) for p in frames],
        "nav": str(nav) if nav else None,
    }


def test_blurred_frame_is_skipped_and_counted(tmp_path):
    src = tmp_path / "frames"
    src.mkdir()
    paths = []
    for k in range(6):
        im = texture(k)
        if k == 3:
            im = cv2.GaussianBlur(im, (0, 0), 6)
        paths.append(src / f"{k + 1:06d}.png")
        cv2.imwrite(str(paths[-1]), im)
    assert sharpness(cv2.imread(str(paths[3]))) < 0.1 * sharpness(cv2.imread(str(paths[0])))
    report = extract_frames(manifest_for(tmp_path, paths), tmp_path / "out")
    assert report["n_read"] == 6 and report["n_kept"] == 5 and report["n_blurred"] == 1
    assert [b["stem"] for b in report["blurred"]] == ["000004"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        p.name for i, p in enumerate(paths) if i != 3
    ]
    # frames are copied byte for byte, not re-encoded
    assert (tmp_path / "out" / "000001.png").read_bytes() == paths[0].read_bytes()


def test_nav_matched_by_stem_or_interpolated_by_time(tmp_path):
    src = tmp_path / "frames"
    src.mkdir()
    paths = []
    for k in range(3):
        paths.append(src / f"{k + 1:06d}.png")
        cv2.imwrite(str(paths[-1]), texture(k))
    nav = tmp_path / "nav.csv"
    nav.write_text(
        "frame,time,lat,lon,depth_m,heading_deg\n"
        "000001,0.0,33.0,-118.0,900,10\n"
        "x,3.0,33.3,-118.3,903,40\n"
    )
    report = extract_frames(manifest_for(tmp_path, paths, nav), tmp_path / "out")
    by_stem = {f["stem"]: f for f in report["frames"]}
    assert by_stem["000001"]["lat"] == pytest.approx(33.0)
    # 000002 is not in nav.csv: at t = 1.5 s it lies half way between the two fixes
    assert by_stem["000002"]["lat"] == pytest.approx(33.15)
    assert by_stem["000002"]["depth_m"] == pytest.approx(901.5)


def test_video_sampled_between_start_and_end(tmp_path):
    video = tmp_path / "video.mp4"
    fps, n = 10, 100
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), fps, (160, 120))
    for k in range(n):
        im = texture(k % 7)
        cv2.putText(im, f"{k:03d}", (10, 60), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (255, 255, 255), 3)
        writer.write(im)
    writer.release()
    manifest = {
        "object_id": "o1",
        "folder": str(tmp_path),
        "source": "video",
        "video": str(video),
        "start_s": 1.0,
        "end_s": 7.0,
        "nav": None,
    }
    report = extract_frames(manifest, tmp_path / "out", {"frame_step_s": 1.5, "blur_ratio": 0})
    times = [f["time_s"] for f in report["frames"]]
    assert times == pytest.approx([1.0, 2.5, 4.0, 5.5])
    assert [f["stem"] for f in report["frames"]] == ["000001", "000002", "000003", "000004"]
    # the frame written at t = 2.5 s is frame 25 of the clip (its texture is 25 % 7)
    got = cv2.imread(str(tmp_path / "out" / "000002.jpg")).astype(float)
    errs = [np.abs(got[80:] - texture(s)[80:].astype(float)).mean() for s in range(7)]
    assert int(np.argmin(errs)) == 25 % 7


def test_video_start_past_end_is_refused(tmp_path):
    video = tmp_path / "video.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10, (160, 120))
    for k in range(10):
        writer.write(texture(k))
    writer.release()
    manifest = {"object_id": "o1", "folder": str(tmp_path), "source": "video"}
    manifest.update({"video": str(video), "start_s": 5.0, "end_s": None, "nav": None})
    with pytest.raises(ValueError, match="past the end"):
        extract_frames(manifest, tmp_path / "out")


def test_long_clip_is_thinned_evenly_after_blur_rejection(tmp_path):
    """23 frames, every fifth blurred: 18 sharp ones, thinned to 7 evenly spaced over the clip
    (first and last kept); the folder holds exactly those."""
    src = tmp_path / "frames"
    src.mkdir()
    paths = []
    for k in range(23):
        im = texture(k, (48, 64))
        if k % 5 == 2:
            im = cv2.GaussianBlur(im, (0, 0), 6)
        paths.append(src / f"{k + 1:06d}.png")
        cv2.imwrite(str(paths[-1]), im)
    report = extract_frames(manifest_for(tmp_path, paths), tmp_path / "out", {"max_frames": 7})
    sharp = [f"{k + 1:06d}" for k in range(23) if k % 5 != 2]
    assert report["n_blurred"] == 5 and report["n_kept"] == 7 and report["n_thinned"] == 11
    kept = [f["stem"] for f in report["frames"]]
    assert kept == [sharp[i] for i in (0, 3, 6, 8, 11, 14, 17)]
    gaps = np.diff([sharp.index(s) for s in kept])
    assert gaps.max() - gaps.min() <= 1
    assert sorted(p.stem for p in (tmp_path / "out").iterdir()) == kept
