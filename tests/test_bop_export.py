"""The BOP export read back with BOP's own conventions (docs/bop_datasets_format.md and the
BOP 2019 results format of bop_toolkit): an independent reader and MSSD/MSPD scorer here,
written from those documents, must reproduce the workflow's own metrics.csv within 1e-6."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from poseidon.core.io import read_json, write_json
from poseidon.evaluate import bop_export
from poseidon.evaluate.evaluate import run as evaluate
from poseidon.evaluate.results_table import run as results_table
from poseidon.geometry.transforms import make_T

K = np.array([[420.0, 0, 159.5], [0, 420.0, 119.5], [0, 0, 1]])
WIDTH, HEIGHT = 320, 240
TOL = 1e-6
MAX_SYM_DISC_STEP = 0.01  # bop_toolkit's default for MSSD and MSPD
THRESHOLDS = {"mssd": np.arange(0.05, 0.51, 0.05), "mspd": np.arange(5, 51, 5)}  # bop19


# --- an independent BOP reader and scorer -----------------------------------------------


def read_results(path: Path) -> dict:
    """(scene_id, im_id, obj_id) -> list of (score, R, t_mm) from a BOP 2019 results CSV."""
    lines = path.read_text().splitlines()
    assert lines[0] == "scene_id,im_id,obj_id,score,R,t,time"
    out = {}
    for line in lines[1:]:
        scene, im, obj, score, R, t, _time = line.split(",")
        R = np.array(R.split(), dtype=float).reshape(3, 3)
        t = np.array(t.split(), dtype=float)
        out.setdefault((int(scene), int(im), int(obj)), []).append((float(score), R, t))
    return out


def bop_syms(info: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """(R, t mm) symmetries of a models_info entry, discretised as the BOP paper says: the
    continuous ones in ceil(pi / step) rotations, combined with the discrete ones."""
    disc = [(np.eye(3), np.zeros(3))]
    for s in info.get("symmetries_discrete", []):
        T = np.reshape(s, (4, 4))
        disc.append((T[:3, :3], T[:3, 3]))
    cont = []
    for s in info.get("symmetries_continuous", []):
        n = math.ceil(math.pi / MAX_SYM_DISC_STEP)
        axis, off = np.asarray(s["axis"], float), np.asarray(s["offset"], float)
        for k in range(n):
            R = Rotation.from_rotvec(axis / np.linalg.norm(axis) * 2 * math.pi * k / n).as_matrix()
            cont.append((R, off - R @ off))
    if not cont:
        return disc
    return [(Rc @ Rd, Rc @ td + tc) for Rd, td in disc for Rc, tc in cont]


def errors(R_e, t_e, R_g, t_g, pts, syms, K):
    """(MSSD mm, MSPD px): min over symmetries of the largest vertex / projection distance."""

    def proj(P):
        uv = P @ K.T
        return uv[:, :2] / uv[:, 2:]

    est = pts @ R_e.T + t_e
    uv_est = proj(est)
    mssd, mspd = np.inf, np.inf
    for R_s, t_s in syms:
        gt = pts @ (R_g @ R_s).T + (R_g @ t_s + t_g)
        mssd = min(mssd, np.linalg.norm(est - gt, axis=1).max())
        mspd = min(mspd, np.linalg.norm(uv_est - proj(gt), axis=1).max())
    return mssd, mspd


def bop_scores(bop: Path, results: str) -> dict:
    """Per scene: per-target errors and AR_MSSD / AR_MSPD as bop_toolkit's localization
    scores define them (the top-scored estimate per target; MSSD over the diameter and MSPD
    times 640 / width against the thresholds; a target without an estimate is wrong)."""
    mapping = json.loads(next(bop.glob("*/poseidon_ids.json")).read_text())
    ds = bop / mapping["dataset"]
    info = json.loads((ds / "models_eval/models_info.json").read_text())
    info = {int(k): v for k, v in info.items()}
    ests = read_results(bop / results)
    out = {}
    targets = json.loads((ds / "test_targets_bop19.json").read_text())
    for scene in sorted({t["scene_id"] for t in targets}):
        folder = ds / "test" / f"{scene:06d}"
        scene_gt = json.loads((folder / "scene_gt.json").read_text())
        cams = json.loads((folder / "scene_camera.json").read_text())
        width = mapping["scenes"][str(scene)]["width"]
        errs = {}
        for t in (t for t in targets if t["scene_id"] == scene):
            im, obj = t["im_id"], t["obj_id"]
            (gt,) = [g for g in scene_gt[str(im)] if g["obj_id"] == obj]
            mesh = trimesh.load(ds / "models_eval" / f"obj_{obj:06d}.ply", process=False)
            cands = ests.get((scene, im, obj))
            if not cands:
                errs[im] = (np.inf, np.inf)
                continue
            _, R_e, t_e = max(cands, key=lambda c: c[0])
            R_g = np.reshape(gt["cam_R_m2c"], (3, 3))
            K_im = np.reshape(cams[str(im)]["cam_K"], (3, 3))
            errs[im] = errors(
                R_e,
                t_e,
                R_g,
                np.asarray(gt["cam_t_m2c"]),
                np.asarray(mesh.vertices),
                bop_syms(info[obj]),
                K_im,
            )
        e = np.array(list(errs.values()))
        diameter = info[obj]["diameter"]
        out[mapping["scenes"][str(scene)]["object_id"]] = {
            "errors": errs,
            "ar_mssd": np.mean([(e[:, 0] / diameter < th).mean() for th in THRESHOLDS["mssd"]]),
            "ar_mspd": np.mean([(e[:, 1] * 640 / width < th).mean() for th in THRESHOLDS["mspd"]]),
        }
    return out


# --- a hand-built dive in the workflow's file formats --------------------------------------


def rotation(k: int) -> np.ndarray:
    return Rotation.from_euler("xyz", [1.2 + 0.1 * k, 0.2 * k, 0.3]).as_matrix()


def build_dive(root: Path, seed: int = 0) -> dict:
    """Two labelled objects (a barrel, symmetric; a mousetrap, 4-fold) and an unlabelled
    one, each with pose.json, hypotheses.json, cameras.json, burial.json and metrics.json as
    the workflow writes them, estimates spread over the BOP thresholds, and metrics.csv."""
    rng = np.random.default_rng(seed)
    objects = {"a1": "barrel", "b2": "mousetrap", "c3": "barrel"}
    paths = {k: [] for k in ("pose", "hypotheses", "cameras", "burial")}
    labelled, cads, metrics = {}, {}, []
    for oid, model in objects.items():
        folder = root / oid
        folder.mkdir(parents=True)
        stems = [f"{k + 1:06d}" for k in range(8)]
        gt_T = {s: make_T(rotation(k), [0.1 * k - 0.3, 0.05 * k, 4.0]) for k, s in enumerate(stems)}
        up = np.array([0.0, -1.0, -1.0]) / np.sqrt(2)  # seafloor normal, towards the camera
        floor = make_T(np.column_stack([[1.0, 0, 0], np.cross(up, [1.0, 0, 0]), up]), [0, 0.1, 4])
        final, hyps = {}, {}
        for k, s in enumerate(stems):
            # A symmetric equivalent of the label: any turn of the barrel, quarter turns of
            # the mousetrap (its four fins).
            angle = rng.uniform(0, 6) if model == "barrel" else np.pi / 2 * rng.integers(4)
            spin = make_T(Rotation.from_rotvec([0, 0, angle]).as_matrix(), [0, 0, 0])
            off = rng.normal(size=3) * rng.uniform(0.0, 0.12)
            tilt = Rotation.from_rotvec(rng.normal(size=3) * rng.uniform(0, 0.08)).as_matrix()
            T = gt_T[s] @ spin
            T_est = make_T(tilt @ T[:3, :3], T[:3, 3] + off)
            if k != 6:  # frame 7 has no final pose (counts as wrong)
                final[s] = {"T_obj2cam": T_est}
            if k != 2:  # frame 3 has no hypothesis
                wrong = make_T(T_est[:3, :3], T_est[:3, 3] + rng.normal(size=3) * 0.3)
                first, second = (T_est, wrong) if k % 2 else (wrong, T_est)
                hyps[s] = [
                    {"R": h[:3, :3], "t": h[:3, 3], "score": sc}
                    for h, sc in ((first, 0.9), (second, 0.4))
                ]
        cams = {
            "units": "m",
            "stage": "undistort",
            "frames": {s: {"K": K, "width": WIDTH, "height": HEIGHT} for s in stems},
        }
        docs = {
            "pose": {"units": "m", "status": "ok", "frames": final},
            "hypotheses": {"units": "m", "seconds_per_frame": 0.25, "frames": hyps},
            "cameras": cams,
            "burial": {
                "status": "ok",
                "confidence": 0.7,
                "burial_depth_m": 0.2,
                "oriented_height_m": 0.6,
            },
        }
        for key, doc in docs.items():
            paths[key].append(str(write_json(folder / f"{key}.json", doc)))
        cads[oid] = {"cad_model": model, "cad_path": "", "registry": None}
        if oid == "c3":
            continue
        gt = {
            "units": "m",
            "K": K,
            "width": WIDTH,
            "height": HEIGHT,
            "burial_depth_m": 0.25,
            "oriented_height_m": 0.6,
            "frames": {s: {"T_obj2cam": T, "T_floor2cam": floor} for s, T in gt_T.items()},
        }
        labelled[oid] = str(write_json(folder / "gt.json", gt))
        metrics.append(str(folder / "metrics.json"))
        evaluate(
            gt=labelled[oid],
            pose=paths["pose"][-1],
            burial=paths["burial"][-1],
            hypotheses=paths["hypotheses"][-1],
            cameras=paths["cameras"][-1],
            metrics=metrics[-1],
            cad=cads[oid],
            conf={"vsd": False},
        )
    table = root / "burial.csv"
    pd.DataFrame(
        {"object_id": list(objects), "low_confidence": ["False"] * 3, "backends": ["pose:x"] * 3}
    ).to_csv(table, index=False)
    out = {
        k: root / n
        for k, n in [
            ("metrics", "metrics.csv"),
            ("table2", "table2.csv"),
            ("table2_md", "table2.md"),
            ("hist", "h.png"),
            ("hist2d", "h2.png"),
        ]
    }
    results_table(object_metrics=metrics, table=table, labelled=labelled, **out)
    return {"objects": list(objects), "labelled": labelled, "cads": cads, **paths}


def compare(bop: Path, metrics_csv: Path, object_metrics: dict, final: str, mono: str) -> float:
    """Largest difference between the BOP scoring of the export and the workflow's scores
    (metrics.csv's recalls, metrics.json's per-frame MSSD / MSPD); asserts it is below 1e-6."""
    table = pd.read_csv(metrics_csv, dtype={"object_id": str}).set_index("object_id")
    mapping = json.loads(next(bop.glob("*/poseidon_ids.json")).read_text())
    diffs = []
    for results, prefix, per_frame in (
        (final, "multiview", ("multiview",)),
        (mono, "mono", ("monocular",)),
    ):
        scores = bop_scores(bop, results)
        assert set(scores) == set(table.index)
        for oid, s in scores.items():
            for key in ("ar_mssd", "ar_mspd"):
                diffs.append(abs(s[key] - table.loc[oid, f"{prefix}_{key}"]))
            doc = read_json(object_metrics[oid])
            for key in per_frame:
                doc = doc[key]
            scene = next(v for v in mapping["scenes"].values() if v["object_id"] == oid)
            # per_frame follows gt.json's sorted stems (the monocular one names none).
            labelled = sorted(scene["images"][str(im)] for im in s["errors"])
            images = {stem: int(i) for i, stem in scene["images"].items()}
            for k, entry in enumerate(doc["per_frame"]):
                stem = entry.get("stem", labelled[k])
                mssd_mm, mspd = s["errors"][images[stem]]
                if entry["mssd_m"] is None or math.isinf(entry["mssd_m"]):
                    assert math.isinf(mssd_mm) and math.isinf(mspd)
                    continue
                diffs += [abs(mssd_mm / 1000 - entry["mssd_m"]), abs(mspd - entry["mspd_px"])]
    worst = float(max(diffs))
    assert worst < TOL, worst
    return worst


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("bopdive")
    dive = build_dive(root / "results" / "d-1_x")
    start = time.perf_counter()
    mapping = bop_export.run(
        pose=dive["pose"],
        hypotheses=dive["hypotheses"],
        cameras=dive["cameras"],
        burial=dive["burial"],
        bop=root / "bop",
        objects=dive["objects"],
        labelled=dive["labelled"],
        cads=dive["cads"],
        dive="d-1_x",
    )
    print(f"bop_export.run: {time.perf_counter() - start:.2f} s")
    return root, dive, mapping


def test_bop_scoring_of_the_export_reproduces_metrics_csv(exported):
    """Final and monocular top-1 recalls per object, and every per-frame MSSD / MSPD."""
    root, dive, mapping = exported
    assert mapping["dataset"] == "d1x"
    table = pd.read_csv(root / "results/d-1_x/metrics.csv", dtype={"object_id": str})
    # The case is not trivial: recalls strictly between 0 and 1.
    for col in ("multiview_ar_mssd", "multiview_ar_mspd", "mono_ar_mssd"):
        assert ((table[col] > 0.05) & (table[col] < 0.95)).all(), table[col]
    metrics = {o: Path(p).with_name("metrics.json") for o, p in dive["labelled"].items()}
    worst = compare(
        root / "bop",
        root / "results/d-1_x/metrics.csv",
        metrics,
        "poseidon_d1x-test.csv",
        "poseidonmono_d1x-test.csv",
    )
    print(f"largest difference from the workflow's scores: {worst:.3g}")


def test_export_units_rows_and_labels(exported):
    """t in mm is 1000 x the workflow's metres, R orthonormal, one row per posed (scene,
    image); labels, cameras and models in BOP's layout and units."""
    root, dive, mapping = exported
    bop = root / "bop"
    final = read_results(bop / "poseidon_d1x-test.csv")
    mono = read_results(bop / "poseidonmono_d1x-test.csv")
    assert all(len(v) == 1 for v in [*final.values(), *mono.values()])
    assert len(final) == 3 * 7 and len(mono) == 3 * 7
    for index, oid in enumerate(dive["objects"]):
        scene = mapping["scenes"][str(index + 1)]
        assert scene["object_id"] == oid and scene["cad_model"] == dive["cads"][oid]["cad_model"]
        assert (scene["width"], scene["height"]) == (WIDTH, HEIGHT)
        pose = read_json(dive["pose"][index])["frames"]
        top1 = read_json(dive["hypotheses"][index])["frames"]
        for im, stem in scene["images"].items():
            key = (index + 1, int(im), scene["obj_id"])
            if stem in pose:
                ((score, R, t),) = final[key]
                T = np.asarray(pose[stem]["T_obj2cam"])
                np.testing.assert_allclose(t, 1000 * T[:3, 3], rtol=0, atol=1e-9)
                np.testing.assert_allclose(R, T[:3, :3], rtol=0, atol=1e-12)
                np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
                assert score == 0.7
            else:
                assert key not in final
            if stem in top1:
                ((score, R, t),) = mono[key]
                np.testing.assert_allclose(t, 1000 * np.asarray(top1[stem][0]["t"]), atol=1e-9)
                assert score == 0.9
    ds = bop / "d1x"
    info = json.loads((ds / "models/models_info.json").read_text())
    assert set(info) == {"1", "2"} and mapping["obj_ids"] == {"barrel": 1, "mousetrap": 2}
    barrel = info["1"]
    assert barrel["diameter"] == pytest.approx(1297.717)
    assert barrel["symmetries_continuous"] == [{"axis": [0.0, 0.0, 1.0], "offset": [0.0] * 3}]
    assert len(info["2"]["symmetries_discrete"]) == 3 and "symmetries_continuous" not in info["2"]
    mesh = trimesh.load(ds / "models_eval/obj_000001.ply", process=False)
    lo, size = mesh.vertices.min(axis=0), np.ptp(mesh.vertices, axis=0)
    assert [barrel[k] for k in ("min_x", "min_y", "min_z")] == pytest.approx(lo, abs=1e-3)
    assert [barrel[k] for k in ("size_x", "size_y", "size_z")] == pytest.approx(size, abs=1e-3)
    assert size.max() > 500  # millimetres
    gt = read_json(dive["labelled"]["a1"])["frames"]["000002"]["T_obj2cam"]
    (entry,) = json.loads((ds / "test/000001/scene_gt.json").read_text())["2"]
    assert entry["obj_id"] == 1
    np.testing.assert_allclose(entry["cam_t_m2c"], 1000 * np.asarray(gt)[:3, 3])
    cam = json.loads((ds / "test/000001/scene_camera.json").read_text())["2"]
    assert cam["cam_K"] == K.ravel().tolist() and cam["depth_scale"] == 1.0
    (info1,) = json.loads((ds / "test/000001/scene_gt_info.json").read_text())["2"]
    assert 0 < info1["px_count_visib"] < info1["px_count_all"]  # the floor hides some
    assert info1["visib_fract"] == info1["px_count_visib"] / info1["px_count_all"]
    targets = json.loads((ds / "test_targets_bop19.json").read_text())
    assert len(targets) == 16 and {t["scene_id"] for t in targets} == {1, 2}
    assert not (ds / "test/000003/scene_gt.json").exists()
    assert (ds / "test/000003/scene_camera.json").exists()


def test_symmetries_go_to_millimetres():
    """Offsets and discrete translations (meters in models.yaml) are written in mm."""
    T = make_T(Rotation.from_euler("z", 180, degrees=True).as_matrix(), [0.01, -0.02, 0.3])
    out = bop_export.bop_symmetries(
        {
            "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0.05, 0, -0.1]}],
            "symmetries_discrete": [T.ravel().tolist()],
        }
    )
    assert out["symmetries_continuous"] == [
        {"axis": [0.0, 0.0, 1.0], "offset": [50.0, 0.0, -100.0]}
    ]
    disc = np.array(out["symmetries_discrete"][0]).reshape(4, 4)
    np.testing.assert_allclose(disc[:3, 3], [10.0, -20.0, 300.0])
    np.testing.assert_allclose(disc[:3, :3], T[:3, :3], atol=1e-15)


def test_bad_method_and_dive_names():
    with pytest.raises(ValueError, match="letters and digits"):
        bop_export.result_files("d1", "my_method")
    with pytest.raises(ValueError, match="no letters or digits"):
        bop_export.dataset_name("-_.")
    assert bop_export.image_ids(["000010", "000002"]) == {"000002": 2, "000010": 10}
    assert bop_export.image_ids(["b", "a"]) == {"a": 0, "b": 1}


@pytest.mark.slow
def test_integration_run_writes_bop_files_that_score_as_its_metrics_csv(integration):
    """The real workflow's bop_export (in the default DAG): the exported final and monocular
    poses, scored with BOP's conventions, give that run's metrics.csv and metrics.json."""
    _, out = integration
    dive = out / "itest"
    metrics = {p.parent.name: p for p in dive.glob("*/metrics.json")}
    assert metrics
    worst = compare(
        dive / "bop",
        dive / "metrics.csv",
        metrics,
        "poseidon_itest-test.csv",
        "poseidonmono_itest-test.csv",
    )
    print(f"largest difference from the run's scores: {worst:.3g}")
