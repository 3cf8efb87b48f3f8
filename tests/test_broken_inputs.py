"""Broken objects in a dive: each keeps a row whose status says why, and the good one finishes.

One synthetic dive holds the integration clip and copies of it broken in the ways a survey's
files break (a wrong CAD name, coordinates mistyped, a frame cut short, too few or black
frames ...), with objects.csv saved as Excel saves it (byte-order mark, CRLF). The real
workflow runs once, on the template sets of conftest's ``integration`` run (``templates_dir``:
they are not built again); the good object's depth is also the second run from scratch of the
integration clip but for those sets (determinism: within 1 mm of that run).
"""

from __future__ import annotations

import csv
import json
import shutil

import cv2
import numpy as np
import pytest

from conftest import INTEGRATION_CLIP, INTEGRATION_CONFIG, run_workflow
from poseidon.synth import generate_dive

CASES = {
    "unknown_cad": ("cad_model", "barel", "input: ", "barel"),
    "lat_95": ("lat", "95", "input: ", "'lat'"),
    "lon_west": ("lon", "118.45W", "input: ", "118.45W"),
    "empty_frames": (None, None, "input: ", "no frames"),
    "zero_byte": (None, None, "input: ", "zero-byte image"),
    "truncated": (None, None, "input: ", "truncated JPEG"),
    "two_sizes": (None, None, "input: ", "must share one size"),
    "stray_masks": (None, None, "input: ", "match no frame"),
    "non_rigid_gt": (None, None, "input: ", "not a rigid transform"),
    "two_frames": (None, None, "input: ", "at least 3 frames"),
    "black": (None, None, "sfm: ", "registered no image pair"),
}
"""object_id: (objects.csv column changed, its value, status prefix, what the status names)."""


def _break(folder, case: str) -> None:
    frames = sorted((folder / "frames").iterdir())
    if case == "empty_frames":
        for p in frames:
            p.unlink()
    elif case == "zero_byte":
        frames[3].write_bytes(b"")
    elif case == "truncated":
        data = frames[3].read_bytes()
        frames[3].write_bytes(data[: len(data) // 2])
    elif case == "two_sizes":
        im = cv2.imread(str(frames[3]))
        cv2.imwrite(str(frames[3]), cv2.resize(im, None, fx=0.5, fy=0.5))
    elif case == "stray_masks":
        (folder / "masks").mkdir()
        cv2.imwrite(str(folder / "masks" / "frame_0001.png"), np.zeros((8, 8), np.uint8))
    elif case == "non_rigid_gt":
        gt = json.loads((folder / "gt.json").read_text())
        stem = next(iter(gt["frames"]))
        T = np.array(gt["frames"][stem]["T_obj2cam"])
        T[:3, :3] *= 1.3
        gt["frames"][stem]["T_obj2cam"] = T.tolist()
        (folder / "gt.json").write_text(json.dumps(gt))
    elif case == "two_frames":
        for p in frames[2:]:
            p.unlink()
        gt = json.loads((folder / "gt.json").read_text())
        gt["frames"] = {p.stem: gt["frames"][p.stem] for p in frames[:2] if p.stem in gt["frames"]}
        (folder / "gt.json").write_text(json.dumps(gt))
    elif case == "black":
        for p in frames:
            cv2.imwrite(str(p), np.zeros_like(cv2.imread(str(p))))


@pytest.mark.slow
def test_broken_objects_keep_their_rows_and_the_good_one_finishes(tmp_path, integration):
    dive = generate_dive(tmp_path / "dive", name="broken", **INTEGRATION_CLIP)
    with open(dive / "objects.csv", newline="") as fh:
        (good,) = list(csv.DictReader(fh))
    rows = [good]
    for oid, (column, value, _, _) in CASES.items():
        shutil.copytree(dive / good["object_id"], dive / oid)
        _break(dive / oid, oid)
        rows.append({**good, "object_id": oid, **({column: value} if column else {})})
    rows.append({**good, "object_id": "../../x"})
    lines = [",".join(good)] + [",".join(str(r[k]) for k in good) for r in rows]
    (dive / "objects.csv").write_bytes(b"\xef\xbb\xbf" + "\r\n".join(lines).encode() + b"\r\n")

    first_dive, first_out = integration
    shared = first_out / "templates"
    built = {p: p.stat().st_mtime_ns for p in shared.glob("*/*/templates.json")}
    out = run_workflow(tmp_path, dive, **INTEGRATION_CONFIG, templates_dir=str(shared))
    assert built and {p: p.stat().st_mtime_ns for p in shared.glob("*/*/templates.json")} == built
    assert not (out / "templates").exists(), "the shared sets were built again"
    with open(out / "broken" / "burial.csv", newline="") as fh:
        table = {row["object_id"]: row for row in csv.DictReader(fh)}
    assert set(table) == {r["object_id"] for r in rows}
    assert table[good["object_id"]]["status"] == "ok", table[good["object_id"]]["status"]
    assert table[good["object_id"]]["burial_depth_m"] != ""
    for oid, (_, _, prefix, named) in CASES.items():
        status = table[oid]["status"]
        assert status != "ok" and status.startswith(prefix) and named in status, (oid, status)
        assert table[oid]["burial_depth_m"] == "" and table[oid]["low_confidence"] == "True"
    assert "'object_id'" in table["../../x"]["status"]
    assert not (tmp_path / "x").exists() and not (out.parent / "x").exists()

    oid = good["object_id"]
    frames = sorted((first_dive / oid / "frames").iterdir())
    assert [p.read_bytes() for p in frames] == [
        (dive / oid / "frames" / p.name).read_bytes() for p in frames
    ], "the same clip"
    first = json.loads((first_out / "itest" / oid / "burial.json").read_text())
    difference = abs(float(table[oid]["burial_depth_m"]) - first["burial_depth_m"])
    print(f"two runs from scratch: burial depths {difference * 1000:.3f} mm apart")
    assert difference <= 1e-3
