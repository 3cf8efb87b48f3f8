"""The segment stage: hull, backends (tiny real Grounding DINO + SAM, provided, geometric), DAG."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial.transform import Rotation

os.environ["HF_HUB_OFFLINE"] = "1"

from conftest import REPO, write_dive  # noqa: E402
from poseidon.core.io import read_json, write_json  # noqa: E402
from poseidon.geometry.transforms import invert, make_T  # noqa: E402
from poseidon.inputs.models import MissingModelError  # noqa: E402
from poseidon.segment.backends.grounded_sam import GroundedSam, top_box  # noqa: E402
from poseidon.segment.dice import dice  # noqa: E402
from poseidon.segment.hull import box_of, convex_hull, points_hull_mask  # noqa: E402
from poseidon.segment.segment import (  # noqa: E402
    BACKENDS,  # noqa: E402
    SegmentInputs,
    load_segmenter,
    object_conf,
    segment_frames,
)
from poseidon.segment.sheet import masks_sheet  # noqa: E402
from tiny_models import build_tiny_models  # noqa: E402

SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory) -> dict[str, Path]:
    return build_tiny_models(tmp_path_factory.mktemp("tiny_models"))


@pytest.fixture
def no_hub_cache(tmp_path, monkeypatch):
    """Absent weights are absent: no real Hugging Face cache is looked at."""
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hub"))


def ragged_square() -> np.ndarray:
    """A 21x21 square (pixels 5..25) with holes, bays cut into three sides, and corners kept."""
    mask = np.zeros((40, 40), np.uint8)
    mask[5:26, 5:26] = 1
    mask[10:14, 9:20] = 0  # hole
    mask[17, 12] = 0  # pinhole
    mask[5:15, 12:18] = 0  # bay from the top edge
    mask[14:22, 5:11] = 0  # bay from the left edge
    mask[20:26, 15:19] = 0  # bay from the bottom edge
    return mask


def test_hull_fills_holes_and_bays_exactly():
    ragged = ragged_square()
    assert ragged.sum() < 441
    hull = convex_hull(ragged)
    assert hull.dtype == bool and hull.sum() == 441 and hull[5:26, 5:26].all()
    assert np.array_equal(convex_hull(hull), hull)
    triangle = np.zeros((20, 20), np.uint8)
    triangle[[0, 0, 10], [0, 10, 0]] = 1
    assert convex_hull(triangle).sum() == 66  # x + y <= 10
    assert not convex_hull(np.zeros((5, 5))).any()


def test_points_hull_is_clipped_to_the_image():
    square = np.array([[-10, -10], [10, -10], [10, 10], [-10, 10]], float)
    mask = points_hull_mask(square, (30, 40))
    assert mask.sum() == 121 and mask[:11, :11].all()
    assert box_of(mask) == [0.0, 0.0, 11.0, 11.0]
    assert not points_hull_mask(square - 100, (30, 40)).any()


def test_top_box_is_the_highest_score():
    boxes = np.array([[0, 0, 5, 5], [10, 10, 20, 20], [1, 2, 3, 4]], float)
    assert top_box(boxes, np.array([0.5, 0.9, 0.7])) == ([10.0, 10.0, 20.0, 20.0], 0.9)
    assert top_box(np.zeros((0, 4)), np.zeros(0)) is None


def test_backends_are_found_by_name_and_settings_checked():
    assert set(BACKENDS.names()) == {"grounded_sam", "provided", "geometric"}
    with pytest.raises(ValueError, match=r"unknown backend 'sam3' \(known: grounded_sam"):
        load_segmenter("sam3")
    with pytest.raises(ValueError, match="unknown setting.*box_treshold"):
        load_segmenter("grounded_sam", {"box_treshold": 0.3})


def test_overrides_per_dive_then_per_object():
    section = {
        "backend": "geometric",
        "geometric": {"link": 0.05},
        "provided": {},
        "overrides": {"d1": {"backend": "provided"}, "d1/o2": {"backend": "geometric"}},
    }
    assert object_conf(section, "d1", "o1") == {"backend": "provided", "hull": True, "provided": {}}
    assert object_conf(section, "d1", "o2")["geometric"] == {"link": 0.05}
    assert object_conf(section, "d2", "o1")["backend"] == "geometric"


def frames(folder: Path, n: int = 3, shape=(72, 96)) -> dict[str, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    out = {}
    for k in range(n):
        path = folder / f"{k + 1:06d}.png"
        cv2.imwrite(str(path), rng.integers(0, 255, (*shape, 3), dtype=np.uint8))
        out[path.stem] = path
    return out


def read_mask(path: Path) -> np.ndarray:
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint8 and raw.ndim == 2 and set(np.unique(raw)) <= {0, 255}
    return raw > 0


def tiny_conf(tiny_models, **settings) -> dict:
    models = {k: str(v) for k, v in tiny_models.items()}
    block = {"models": models, "device": "cpu", "batch_size": 2, **settings}
    return {"backend": "grounded_sam", "hull": True, "grounded_sam": block}


def test_grounded_sam_real_path_on_tiny_models(tiny_models, tmp_path):
    images = frames(tmp_path / "images")
    inputs = SegmentInputs(images=images, prompt="Seabed underwater junk")
    conf = tiny_conf(tiny_models, box_threshold=0.0, text_threshold=0.0)
    report = read_json(segment_frames(conf, inputs, tmp_path / "masks", tmp_path / "masks.json"))
    assert report["backend"] == "grounded_sam" and report["n_frames"] == 3
    models = {k: str(v) for k, v in tiny_models.items()}
    assert report["info"] == {"device": "cpu", "models": models, "batches": 2}  # 2 + 1 frames
    segmenter = load_segmenter("grounded_sam", conf["grounded_sam"])
    rgb = [cv2.imread(str(p))[..., ::-1] for p in images.values()]
    prompt = "Seabed underwater junk"
    found = segmenter.detect(rgb[:2], prompt) + segmenter.detect(rgb[2:], prompt)  # batches of 2
    masked = 0
    for (stem, path), (boxes, scores) in zip(images.items(), found, strict=True):
        row = report["frames"][stem]
        assert row["backend"] == "grounded_sam"
        assert len(scores) > 1  # several boxes: the top one must be chosen
        assert row["score"] == pytest.approx(scores.max(), abs=1e-6)
        assert row["box"] == pytest.approx(boxes[np.argmax(scores)].tolist(), abs=1e-4)
        if row["mask"] is None:
            assert stem in report["missing"] and row["reason"] == "SAM mask is empty"
            continue
        masked += 1
        mask = read_mask(tmp_path / "masks" / row["mask"])
        assert mask.shape == cv2.imread(str(path)).shape[:2] == (row["height"], row["width"])
        assert row["area"] == mask.sum() > 0
        assert np.array_equal(convex_hull(mask), mask)
    assert masked >= 2


def test_grounded_sam_keeps_the_top_box_and_lists_frames_without_one(
    tiny_models, tmp_path, monkeypatch
):
    images = frames(tmp_path / "images")
    detections = {
        "000001": (np.array([[2, 2, 20, 20], [40, 20, 90, 70]], float), np.array([0.4, 0.9])),
        "000002": (np.zeros((0, 4)), np.zeros(0)),
        "000003": (np.array([[10, 10, 60, 50]], float), np.array([0.6])),
    }
    seen_boxes = []
    real_sam = GroundedSam.masks_in_boxes

    def fake_detect(self, images_rgb, prompt):
        assert prompt == "a rusty drum"
        return [detections[s] for s in list(images)[: len(images_rgb)]]

    def record_sam(self, images_rgb, boxes):
        seen_boxes.extend(boxes)
        return real_sam(self, images_rgb, boxes)

    monkeypatch.setattr(GroundedSam, "detect", fake_detect)
    monkeypatch.setattr(GroundedSam, "masks_in_boxes", record_sam)
    conf = tiny_conf(tiny_models, prompt="a rusty drum", batch_size=8)
    report = read_json(
        segment_frames(conf, SegmentInputs(images), tmp_path / "m", tmp_path / "m.json")
    )
    assert seen_boxes == [[40.0, 20.0, 90.0, 70.0], [10.0, 10.0, 60.0, 50.0]]
    assert report["frames"]["000001"]["score"] == pytest.approx(0.9)
    assert "000002" in report["missing"] and not (tmp_path / "m" / "000002.png").exists()
    assert "no box for 'a rusty drum'" in report["frames"]["000002"]["reason"]
    assert sorted(report["frames"]) == sorted(images)


def test_grounded_sam_offline_without_weights_stops_with_the_fetch_command(tmp_path, no_hub_cache):
    conf = {"backend": "grounded_sam", "grounded_sam": {"models_dir": str(tmp_path / "none")}}
    with pytest.raises(MissingModelError) as err:
        segment_frames(
            conf, SegmentInputs(frames(tmp_path / "i", 1)), tmp_path / "m", tmp_path / "m.json"
        )
    message = str(err.value)
    assert "IDEA-Research/grounding-dino-tiny" in message and "poseidon fetch-models" in message
    assert not (tmp_path / "m.json").exists()


def test_provided_masks_are_cropped_checked_and_missing_listed(tmp_path):
    images = frames(tmp_path / "images", 3, shape=(20, 30))
    raw = tmp_path / "dive_masks"
    raw.mkdir()
    full = np.zeros((30, 40), np.uint8)
    full[12:20, 14:30] = 255
    full[15, 20] = 0
    cv2.imwrite(str(raw / "000001.png"), full)
    cv2.imwrite(str(raw / "000002.png"), np.zeros((30, 40), np.uint8))
    inputs = SegmentInputs(images, masks={p.stem: p for p in raw.iterdir()}, crop=[10, 5, 40, 25])
    report = read_json(
        segment_frames({"backend": "provided"}, inputs, tmp_path / "m", tmp_path / "m.json")
    )
    row = report["frames"]["000001"]
    assert row["box"] == [4.0, 7.0, 20.0, 15.0] and row["area"] == 8 * 16 and row["score"] == 1
    assert report["missing"] == ["000002", "000003"]
    assert "empty" in report["frames"]["000002"]["reason"]
    cv2.imwrite(str(raw / "000001.png"), np.zeros((11, 11), np.uint8))
    # A broken mask fails this object only: masks.json says which file and why.
    bad = read_json(
        segment_frames({"backend": "provided"}, inputs, tmp_path / "m2", tmp_path / "m2.json")
    )
    assert bad["status"].startswith("segment: ") and "000001.png: mask is 11x11" in bad["status"]
    assert bad["missing"] == ["000001", "000002", "000003"] and bad["n_masks"] == 0


def tiny_scene(tmp_path: Path, similarity: np.ndarray, n_frames: int = 8, lid_only: bool = False):
    """A half-buried cylinder and a rock on a plane, seen by an arc of cameras; with
    ``lid_only`` the cylinder stands upright (0.1 of its 0.9 buried) and the cloud has
    points on its top alone, as where stereo cannot match its dark sides.

    Returns the segment inputs (cloud and cameras moved by ``similarity``) and the true
    visible masks of the cylinder by stem.
    """
    from poseidon.geometry.render import Renderer
    from poseidon.synth.trajectory import look_at

    rng = np.random.default_rng(1)
    floor = trimesh.creation.box([8.0, 8.0, 0.02], make_T(np.eye(3), [0, 0, -0.01]))
    R_side = Rotation.from_euler("y", 90, degrees=True).as_matrix()
    drum_pose = make_T(np.eye(3), [0, 0, 0.35]) if lid_only else make_T(R_side, [0, 0, 0.2])
    drum = trimesh.creation.cylinder(0.3, 0.9, sections=48, transform=drum_pose)
    rock = trimesh.creation.box([0.3, 0.3, 0.3], make_T(np.eye(3), [1.9, 0.8, 0.05]))
    w, h = 96, 72
    K = np.array([[80.0, 0, w / 2], [0, 80.0, h / 2], [0, 0, 1]])
    cams, truth = {}, {}
    s = np.cbrt(np.linalg.det(similarity[:3, :3]))
    with Renderer(w, h) as renderer:
        for k, az in enumerate(np.linspace(0.2, 2.6, n_frames)):
            eye = 2.5 * np.array([np.cos(az) * np.cos(0.7), np.sin(az) * np.cos(0.7), np.sin(0.7)])
            T_cam2floor = look_at(eye, np.array([0.0, 0.0, 0.15]))
            T_floor2cam = invert(T_cam2floor)
            out = renderer.render([floor, drum, rock], [T_floor2cam] * 3, K, color=False)
            stem = f"{k + 1:06d}"
            truth[stem] = out.masks[1]
            R = similarity[:3, :3] / s
            T = make_T(R @ T_cam2floor[:3, :3], similarity[:3, :3] @ eye + similarity[:3, 3])
            cams[stem] = {"K": K, "T_cam2world": T, "width": w, "height": h}
    disk = rng.uniform(-3, 3, (20000, 2))
    disk = disk[np.linalg.norm(disk, axis=1) < 3]
    pts = [np.column_stack([disk, rng.normal(0, 0.003, len(disk))])]
    for mesh, n in ((drum, 4000), (rock, 800)):
        surface = trimesh.sample.sample_surface(mesh, n, seed=2)[0]
        low = 0.79 if lid_only and mesh is drum else 0.0
        pts.append(surface[surface[:, 2] > low])
    cloud = np.concatenate(pts) @ similarity[:3, :3].T + similarity[:3, 3]
    import open3d as o3d

    dense = tmp_path / "dense.ply"
    o3d.io.write_point_cloud(str(dense), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud)))
    cameras = write_json(tmp_path / "cameras.json", {"units": "unscaled", "frames": cams})
    images = frames(tmp_path / "images", n_frames + 1, shape=(h, w))
    return SegmentInputs(images, cameras=cameras, dense=dense), truth


def test_floor_plane_is_the_one_with_nothing_below_it():
    """A large slanted face holds more points than the floor; with the cameras given, the
    floor wins because half the floor lies below the slanted plane, and nothing below it."""
    from poseidon.segment.backends.geometric import fit_plane

    rng = np.random.default_rng(0)
    floor = np.column_stack([rng.uniform(-1, 1, (1000, 2)), rng.normal(0, 0.002, 1000)])
    x = rng.uniform(0, 1, 1300)
    face = np.column_stack([x, rng.uniform(-1, 1, 1300), 0.5 * x + rng.normal(0, 0.002, 1300)])
    points = np.vstack([floor, face])
    cameras = np.array([[0.0, -3.0, 2.0], [1.0, -3.0, 2.0]])
    n, _, _ = fit_plane(points, 0.01, 300, np.random.default_rng(1))
    assert abs(n[2]) < 0.95  # most inliers alone: the slanted face
    n, d, inliers = fit_plane(points, 0.01, 300, np.random.default_rng(1), cameras)
    assert abs(n[2]) > 0.999 and abs(d) < 0.005
    assert inliers[:1000].mean() > 0.99 and inliers[1000:].mean() < 0.1


@pytest.mark.parametrize("scale", [0.05, 30.0])
def test_geometric_finds_the_object_at_any_scale_and_orientation(tmp_path, scale):
    S = make_T(Rotation.from_rotvec([0.4, -2.0, 1.1]).as_matrix() * scale, [3.0, -7.0, 1.0])
    inputs, truth = tiny_scene(tmp_path, S)
    report = read_json(
        segment_frames({"backend": "geometric"}, inputs, tmp_path / "m", tmp_path / "m.json")
    )
    assert report["missing"] == ["000009"]  # the extra frame has no camera
    assert "no camera" in report["frames"]["000009"]["reason"]
    scores = [dice(read_mask(tmp_path / "m" / f"{s}.png"), truth[s]) for s in truth]
    assert min(scores) > 0.8 and np.mean(scores) > 0.88
    assert report["info"]["scene_distance"] == pytest.approx(2.5 * scale, rel=0.15)
    assert report["info"]["extended_to_floor"] is False


def test_geometric_masks_an_upright_drum_seen_by_its_lid_alone_down_to_the_floor(tmp_path):
    """Stereo found only the lid of a drum standing 0.8 m proud: its points float 0.79 m
    above the floor, and their hull alone masks the lid. Joined by their feet on the floor,
    the masks cover the drum's side as well."""
    S = make_T(Rotation.from_rotvec([0.4, -2.0, 1.1]).as_matrix() * 3.0, [3.0, -7.0, 1.0])
    inputs, truth = tiny_scene(tmp_path, S, lid_only=True)
    scores = {}
    for fraction in (0.0, 0.5):
        conf = {"backend": "geometric", "geometric": {"float_fraction": fraction}}
        masks, report = tmp_path / f"m{fraction}", tmp_path / f"m{fraction}.json"
        info = read_json(segment_frames(conf, inputs, masks, report))["info"]
        assert info["extended_to_floor"] is (fraction > 0)
        scores[fraction] = [dice(read_mask(masks / f"{s}.png"), truth[s]) for s in truth]
    assert max(scores[0.0]) < 0.5
    assert min(scores[0.5]) > 0.95


def test_qa_picture_draws_masks_and_missing_frames(tmp_path):
    images = frames(tmp_path / "images", 5)
    mask = np.zeros((72, 96), bool)
    mask[10:30, 20:50] = True
    (tmp_path / "m").mkdir()
    cv2.imwrite(str(tmp_path / "m" / "000001.png"), mask.astype(np.uint8) * 255)
    rows = {s: {"backend": "provided", "mask": None, "reason": "no mask"} for s in images}
    rows["000001"] = {"backend": "provided", "mask": "000001.png", "box": [20, 10, 50, 30]}
    report = {"backend": "provided", "frames": rows, "missing": list(images)[1:]}
    out = masks_sheet(images, report, tmp_path / "m", tmp_path / "qa" / "masks.png", columns=4)
    sheet = cv2.imread(str(out))
    assert sheet.shape == (28 + 2 * 240, 4 * 320, 3)
    tile = sheet[28:268, :320].astype(float)
    inside, outside = tile[45:95, 75:160], tile[120:230, 180:300]  # mask at x 67-167, y 33-100
    assert (inside[..., 2] - inside[..., 0]).mean() > 60  # tinted red
    assert abs((outside[..., 2] - outside[..., 0]).mean()) < 15


def dry_run(tmp_path: Path, segment: dict) -> subprocess.CompletedProcess:
    """Dry run for the masks of one object, job counts in stdout."""
    dive = write_dive(tmp_path / "dive", name="d1", objects=("o1",))
    cfg = tmp_path / "survey.yaml"
    settings = {"dives": [str(dive)], "results_dir": str(tmp_path / "out"), "segment": segment}
    cfg.write_text(yaml.safe_dump(settings))
    target = str(tmp_path / "out" / "d1" / "o1" / "masks.json")
    cmd = [SNAKEMAKE, target, "-n", "--nolock", "--quiet", "rules", "--configfile", str(cfg)]
    env = {**os.environ, "HF_HUB_CACHE": str(tmp_path / "hub")}
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300, env=env)


def jobs(proc: subprocess.CompletedProcess) -> set[str]:
    return {line.split()[0] for line in proc.stdout.splitlines() if re.match(r"^\w+\s+\d+$", line)}


def test_dag_follows_the_backend(tmp_path):
    provided = dry_run(tmp_path / "a", {"backend": "provided"})
    assert provided.returncode == 0, provided.stderr
    # Every backend works on the undistorted frames; only the geometric one needs the cloud.
    assert {"preprocess", "sfm", "undistort", "segment"} <= jobs(provided)
    assert "dense" not in jobs(provided)
    geometric = dry_run(tmp_path / "b", {"overrides": {"d1/o1": {"backend": "geometric"}}})
    assert geometric.returncode == 0, geometric.stderr
    assert {"sfm", "dense", "segment"} <= jobs(geometric)


def test_dag_stops_with_the_fetch_command_when_weights_are_missing(tmp_path):
    proc = dry_run(tmp_path, {"overrides": {"d1/o1": {"backend": "grounded_sam"}}})
    assert proc.returncode != 0
    out = proc.stdout + proc.stderr
    assert "d1/o1" in out and "IDEA-Research/grounding-dino-tiny" in out
    assert "poseidon fetch-models" in out
