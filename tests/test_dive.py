"""The dive loader refuses bad input with a message naming the file, key and expectation."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from PIL import Image

from conftest import write_dive
from poseidon.inputs.dive import DiveError, load_dive


def _skip_reason(root, oid="obj_a"):
    dive = load_dive(root)
    assert oid in dive.skipped, f"{oid} was not skipped: {dive.skipped}"
    assert set(dive.objects) == {"obj_b"}, "the other object must still run"
    return dive.skipped[oid]


def test_valid_dive_loads(dive_dir):
    dive = load_dive(dive_dir)
    assert dive.name == "d1"
    assert sorted(dive.objects) == ["obj_a", "obj_b"]
    assert dive.skipped == {}
    obj = dive.objects["obj_a"]
    assert [p.name for p in obj.frames] == ["000001.png", "000002.png", "000003.png"]
    assert obj.cad_model == "barrel" and obj.cad_path.is_file()
    assert obj.lat == pytest.approx(33.60) and obj.lon == pytest.approx(-118.40)
    assert obj.gt is not None and obj.nav is not None and len(obj.masks) == 3
    assert obj.manifest()["source"] == "frames"


def test_misspelt_column_is_named(dive_dir):
    csv = dive_dir / "objects.csv"
    csv.write_text(csv.read_text().replace("cad_model", "cad_modle", 1))
    with pytest.raises(DiveError) as err:
        load_dive(dive_dir)
    msg = str(err.value)
    assert str(csv) in msg and "'cad_model'" in msg and "cad_modle" in msg


def test_missing_column_is_named(dive_dir):
    csv = dive_dir / "objects.csv"
    rows = [",".join(line.split(",")[:3] + line.split(",")[4:]) for line in csv.read_text().split()]
    csv.write_text("\n".join(rows) + "\n")
    with pytest.raises(DiveError, match=r"missing required column 'lon'"):
        load_dive(dive_dir)


def test_unknown_cad_model_skips_only_that_object(dive_dir):
    csv = dive_dir / "objects.csv"
    csv.write_text(csv.read_text().replace("obj_a,barrel", "obj_a,barel", 1))
    why = _skip_reason(dive_dir)
    assert "barel" in why and "barrel" in why and "objects.csv" in why


def test_latitude_out_of_range(dive_dir):
    csv = dive_dir / "objects.csv"
    csv.write_text(csv.read_text().replace("obj_a,barrel,33.60", "obj_a,barrel,95.5", 1))
    why = _skip_reason(dive_dir)
    assert "objects.csv line 2" in why and "'lat'" in why and "95.5" in why and "90" in why


def test_non_numeric_latitude(dive_dir):
    csv = dive_dir / "objects.csv"
    csv.write_text(csv.read_text().replace("obj_a,barrel,33.60", "obj_a,barrel,north", 1))
    why = _skip_reason(dive_dir)
    assert "'lat'" in why and "'north'" in why


def test_object_folder_without_frames(dive_dir):
    for p in (dive_dir / "obj_a" / "frames").iterdir():
        p.unlink()
    why = _skip_reason(dive_dir)
    assert "obj_a/frames" in why and "no frames" in why


def test_zero_byte_image(dive_dir):
    bad = dive_dir / "obj_a" / "frames" / "000002.png"
    bad.write_bytes(b"")
    why = _skip_reason(dive_dir)
    assert str(bad) in why and "zero-byte" in why


def test_unreadable_image(dive_dir):
    bad = dive_dir / "obj_a" / "frames" / "000002.png"
    bad.write_bytes(b"this is not a png at all" * 10)
    why = _skip_reason(dive_dir)
    assert str(bad) in why and "unreadable" in why


def test_masks_matching_no_frame(dive_dir):
    masks = dive_dir / "obj_a" / "masks"
    (masks / "000002.png").rename(masks / "frame_0002.png")
    why = _skip_reason(dive_dir)
    assert str(masks) in why and "frame_0002.png" in why and "match no frame" in why


def test_gt_matrix_not_rigid(dive_dir):
    path = dive_dir / "obj_a" / "gt.json"
    gt = json.loads(path.read_text())
    gt["frames"]["000002"]["T_obj2cam"][0][0] = 2.0
    path.write_text(json.dumps(gt))
    why = _skip_reason(dive_dir)
    assert str(path) in why and "frames.000002.T_obj2cam" in why and "rigid" in why


def test_gt_reflection_refused(dive_dir):
    path = dive_dir / "obj_a" / "gt.json"
    gt = json.loads(path.read_text())
    gt["frames"]["000001"]["T_floor2cam"][2][2] = -1.0
    path.write_text(json.dumps(gt))
    assert "reflection" in _skip_reason(dive_dir)


def test_nav_latitude_out_of_range(dive_dir):
    nav = dive_dir / "obj_a" / "nav.csv"
    nav.write_text(nav.read_text().replace(",33.60,", ",-91,", 1))
    why = _skip_reason(dive_dir)
    assert str(nav) in why and "line 2" in why and "'lat'" in why


def test_bad_dive_yaml_key(dive_dir):
    path = dive_dir / "dive.yaml"
    settings = yaml.safe_load(path.read_text())
    settings["frame_step_s"] = -1
    path.write_text(yaml.safe_dump(settings))
    with pytest.raises(DiveError) as err:
        load_dive(dive_dir)
    assert str(path) in str(err.value) and "'frame_step_s'" in str(err.value)


def test_missing_dive_yaml(dive_dir):
    (dive_dir / "dive.yaml").unlink()
    with pytest.raises(DiveError, match="dive.yaml: file not found"):
        load_dive(dive_dir)


def test_duplicate_object_id_stops_the_dive(tmp_path):
    """Two rows, one results folder: which row is meant cannot be told."""
    root = write_dive(tmp_path / "d", objects=("obj_a", "obj_b"))
    csv = root / "objects.csv"
    csv.write_text(csv.read_text() + "obj_b,barrel,33.6,-118.4,890,\n")
    with pytest.raises(DiveError, match=r"objects.csv: object_id 'obj_b' appears on lines 3, 4"):
        load_dive(root)


def test_overlay_mask_of_the_wrong_size_stops_the_dive(dive_dir):
    Image.fromarray(np.zeros((12, 16), np.uint8)).save(dive_dir / "overlay.png")
    _set(dive_dir, overlay_mask="overlay.png")
    with pytest.raises(DiveError) as err:
        load_dive(dive_dir)
    msg = str(err.value)
    assert "dive.yaml: key 'overlay_mask'" in msg and "is 16x12" in msg and "are 32x24" in msg


def test_overlay_mask_of_the_frames_size_is_accepted(dive_dir):
    Image.fromarray(np.zeros((24, 32), np.uint8)).save(dive_dir / "overlay.png")
    _set(dive_dir, overlay_mask="overlay.png")
    assert set(load_dive(dive_dir).objects) == {"obj_a", "obj_b"}


@pytest.mark.parametrize(
    "crop, expected",
    [
        ([0, 0, 40, 24], "reaches past the 32x24 frames of object obj_a"),
        ([4, 2, 32, 30], "expected x1 <= 32 and y1 <= 24"),
        ([10, 0, 5, 24], "0 <= x0 < x1"),
        ([-2, 0, 20, 20], "-2 is less than the minimum of 0"),
    ],
)
def test_crop_outside_the_frames_stops_the_dive(dive_dir, crop, expected):
    _set(dive_dir, crop=crop)
    with pytest.raises(DiveError, match="dive.yaml: key 'crop") as err:
        load_dive(dive_dir)
    assert expected in str(err.value)


def test_crop_inside_the_frames_is_accepted(dive_dir):
    _set(dive_dir, crop=[2, 2, 32, 24])
    assert set(load_dive(dive_dir).objects) == {"obj_a", "obj_b"}


def test_truncated_jpeg(dive_dir):
    frames = dive_dir / "obj_a" / "frames"
    for p in sorted(frames.iterdir()):
        Image.open(p).convert("RGB").save(p.with_suffix(".jpg"), quality=95)
        p.unlink()
    bad = frames / "000002.jpg"
    data = bad.read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    why = _skip_reason(dive_dir)
    assert str(bad) in why and "truncated JPEG" in why


def test_frames_of_two_sizes(dive_dir):
    bad = dive_dir / "obj_a" / "frames" / "000003.png"
    Image.fromarray(np.zeros((48, 64, 3), np.uint8)).save(bad)
    why = _skip_reason(dive_dir)
    assert str(bad) in why and "is 64x48" in why and "000001.png is 32x24" in why


def test_longitude_with_a_hemisphere_letter(dive_dir):
    csv = dive_dir / "objects.csv"
    csv.write_text(csv.read_text().replace("-118.40", "118.40W", 1))
    why = _skip_reason(dive_dir)
    assert "objects.csv line 2" in why and "'lon'" in why and "118.40W" in why


@pytest.mark.parametrize("oid", ["../../x", "a/b", ".hidden", "x y"])
def test_object_id_that_is_not_a_folder_name(dive_dir, oid):
    csv = dive_dir / "objects.csv"
    csv.write_text(csv.read_text().replace("obj_a,", f"{oid},", 1))
    dive = load_dive(dive_dir)
    assert set(dive.objects) == {"obj_b"}
    (why,) = dive.skipped.values()
    assert "objects.csv line 2" in why and "'object_id'" in why and repr(oid) in why


def test_csv_saved_by_excel_is_accepted(dive_dir):
    """UTF-8 with a byte-order mark and CRLF line ends."""
    csv = dive_dir / "objects.csv"
    text = csv.read_text().replace("\n", "\r\n")
    csv.write_bytes(b"\xef\xbb\xbf" + text.encode())
    nav = dive_dir / "obj_a" / "nav.csv"
    nav.write_bytes(b"\xef\xbb\xbf" + nav.read_text().replace("\n", "\r\n").encode())
    dive = load_dive(dive_dir)
    assert set(dive.objects) == {"obj_a", "obj_b"} and not dive.skipped
    assert dive.objects["obj_a"].lat == pytest.approx(33.60)


def _set(root, **keys):
    path = root / "dive.yaml"
    settings = yaml.safe_load(path.read_text())
    settings.update(keys)
    path.write_text(yaml.safe_dump(settings))


def test_cad_model_as_mesh_path(dive_dir):
    import trimesh

    trimesh.creation.box(extents=(0.2, 0.3, 0.5)).export(dive_dir / "crate.ply")
    csv = dive_dir / "objects.csv"
    csv.write_text(csv.read_text().replace("obj_a,barrel", "obj_a,crate.ply", 1))
    obj = load_dive(dive_dir).objects["obj_a"]
    assert obj.cad_path == dive_dir / "crate.ply"


def test_clip_of_two_frames(dive_dir):
    frames = dive_dir / "obj_a" / "frames"
    (frames / "000003.png").unlink()
    (dive_dir / "obj_a" / "masks" / "000003.png").unlink()
    why = _skip_reason(dive_dir)
    assert str(frames) in why and "2 frame(s)" in why and "at least 3 frames" in why


def test_a_principal_point_alone_is_accepted(dive_dir):
    _set(dive_dir, camera={"principal_point": [16.2, 11.8], "model": "RADIAL"})
    assert load_dive(dive_dir).settings["camera"]["principal_point"] == [16.2, 11.8]


@pytest.mark.parametrize(
    "camera, expected",
    [
        ({"principal_point": [16.0]}, "key 'camera.principal_point'"),
        ({"principal_point": [16, 12], "params": [20, 16, 12]}, "either 'params'"),
        ({"principal_point": [16, 12], "model": "KANNALA"}, "key 'camera.model'"),
        ({"model": "RADIAL"}, "key 'camera'"),
    ],
)
def test_a_bad_camera_stops_the_dive(dive_dir, camera, expected):
    _set(dive_dir, camera=camera)
    with pytest.raises(DiveError) as err:
        load_dive(dive_dir)
    assert str(dive_dir / "dive.yaml") in str(err.value) and expected in str(err.value), err.value
