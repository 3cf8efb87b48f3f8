"""The whole workflow on synthetic dives, every stage scored against the exact ground truth.

Generates one dive per seed, runs the real Snakemake workflow on all of them at once (the
offline backends of config/config.yaml), then scores every object:

- reconstruction (issue 4): frames registered, camera RMS after a similarity fit, focal
  error, reprojection error, dense density / accuracy / coverage, object cloud precision
  and recall (the scoring of eval_reconstruct.py, here on the geometric masks: clouds
  aligned by the cameras then refined on the true scene, and by the cameras alone);
- segmentation (issue 5): mean Dice of the masks against the true visible masks;
- aggregation (issue 7): burial depth and ratio errors and AR_MSSD of the final poses, with
  ICP (the workflow's files) and without it (refine_pose, burial and evaluate rerun here with
  ``icp: false`` on the same upstream files);
- trust (issue 14): the scale's error against the similarity of the true cameras, each
  object's predicted error and low_confidence flag, the recall of errors above 10 cm, the
  share of flagged objects with errors below 5 cm and the mean error of the unflagged;
- the share of the scale: refine_pose, burial and evaluate rerun with the true scale in place
  of the estimated one (``true_scale_`` figures), i.e. the error left once the scale is right.

    .venv/bin/python benchmarks/eval_workflow.py --difficulty normal --seeds 0-9 --work /tmp/ev
    .venv/bin/python benchmarks/eval_workflow.py --work /tmp/ev --score-only  # rescore
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).parent))

from eval_reconstruct import score as score_reconstruction  # noqa: E402
from eval_reconstruct import seeds as parse_seeds  # noqa: E402
from eval_segment import score_object as score_masks  # noqa: E402

from poseidon.aggregate import burial, refine_pose  # noqa: E402
from poseidon.aggregate.scale import scale_cloud, scaled_cameras  # noqa: E402
from poseidon.core.io import read_json, write_json  # noqa: E402
from poseidon.evaluate import evaluate  # noqa: E402
from poseidon.geometry.align import align_cameras  # noqa: E402
from poseidon.geometry.transforms import invert  # noqa: E402
from poseidon.inputs.cad import (
    cad_for,  # noqa: E402
    load_registry,  # noqa: E402
)
from poseidon.synth import build_scene, generate_dive, plan_dive  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))


def workflow_config(args, dives: list[Path]) -> dict:
    """Config overrides of the run: these dives, this results folder, no VSD (not scored)."""
    return {
        "dives": [str(d) for d in dives],
        "results_dir": str(args.work / "results"),
        "evaluate": {"vsd": False},
    }


def dive_name(args, seed: int) -> str:
    """eval-<difficulty>-s<seed>, with the lens named where it is not the default (rov)."""
    lens = "" if args.lens == "rov" else f"-{args.lens}"
    return f"eval-{args.difficulty}{lens}-s{seed}"


def generate(args) -> list[Path]:
    dives = []
    for seed in parse_seeds(args.seeds):
        name = dive_name(args, seed)
        out = args.work / "dives" / name
        if not (out / "dive.yaml").exists():
            generate_dive(
                out, seed, args.objects, args.difficulty, args.frames, args.width, args.height,
                name=name, lens=args.lens,
            )  # fmt: skip
        dives.append(out)
    return dives


def run_workflow(args, dives: list[Path]) -> float:
    cfg = args.work / "config.yaml"
    cfg.write_text(yaml.safe_dump(workflow_config(args, dives)))
    cmd = [SNAKEMAKE, "--cores", str(args.cores), "--nolock", "--configfile", str(cfg)]
    cmd += ["--rerun-triggers", "mtime", "--quiet", "rules"]
    if args.forcerun:
        cmd += ["--forcerun", *args.forcerun]
    t = time.perf_counter()
    with open(args.work / "snakemake.log", "w") as log:
        subprocess.run(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, check=False)
    return time.perf_counter() - t


def rerun_aggregation(
    res: Path, out: Path, dive_obj: Path, cad, conf: dict, scale: Path, scaled: Path, icp: bool
) -> dict:
    """refine_pose, burial and evaluate again on the object's upstream files, into ``out``,
    from ``scale`` (scale.json) and ``scaled`` (its scaled cameras and clouds)."""
    out.mkdir(exist_ok=True)
    refine_pose.run(
        hypotheses=res / "hypotheses.json",
        scale=scale,
        scaled=scaled,
        pose=out / "pose.json",
        cad=cad,
        masks=res / "masks.json",
        masks_dir=res / "masks",
        conf={**conf["refine_pose"], "icp": icp},
    )
    burial.run(
        pose=out / "pose.json",
        scale=scale,
        scaled=scaled,
        cameras=res / "cameras.json",
        burial=out / "burial.json",
        cad=cad,
        masks=res / "masks.json",
        masks_dir=res / "masks",
        conf=conf["burial"],
    )
    return evaluate.run(
        gt=dive_obj / "gt.json",
        pose=out / "pose.json",
        burial=out / "burial.json",
        hypotheses=res / "hypotheses.json",
        cameras=res / "cameras.json",
        metrics=out / "metrics.json",
        cad=cad,
        conf={"vsd": False},
    )


def without_icp(res: Path, dive_obj: Path, cad, conf: dict) -> dict:
    """refine_pose, burial and evaluate again with ICP off, into ``res/no_icp``."""
    scale, scaled = res / "scale.json", res / "scaled"
    return rerun_aggregation(res, res / "no_icp", dive_obj, cad, conf, scale, scaled, False)


def with_true_scale(res: Path, dive_obj: Path, cad, conf: dict, scale_err: float) -> dict:
    """refine_pose, burial and evaluate again with the true scale (s / (1 + scale_err)), into
    ``res/true_scale``: how much of the object's error the scale makes."""
    out = res / "true_scale"
    (out / "scaled").mkdir(parents=True, exist_ok=True)
    sc = read_json(res / "scale.json")
    s_true = sc["s"] / (1.0 + scale_err)
    write_json(out / "scale.json", {**sc, "s": s_true})
    cams = scaled_cameras(read_json(res / "cameras.json"), s_true)
    write_json(out / "scaled" / "cameras.json", {**cams, "status": "ok"})
    for name in ("cloud_object", "cloud_floor"):
        scale_cloud(res / f"{name}.ply", out / "scaled" / f"{name}.ply", s_true)
    return rerun_aggregation(
        res,
        out,
        dive_obj,
        cad,
        conf,
        out / "scale.json",
        out / "scaled",
        conf["refine_pose"]["icp"],
    )


def scale_error(res: Path, dive_obj: Path) -> float | None:
    """``s / s_true - 1``, s_true the scale of the similarity from the reconstruction's
    cameras onto the true ones."""
    sc = read_json(res / "scale.json")
    if sc.get("s") is None:
        return None
    cams, gt = read_json(res / "cameras.json"), read_json(dive_obj / "gt.json")
    stems = sorted(set(cams["frames"]) & set(gt["frames"]))
    T_est = np.array([cams["frames"][k]["T_cam2world"] for k in stems])
    T_true = np.array([invert(np.array(gt["frames"][k]["T_floor2cam"])) for k in stems])
    return float(sc["s"] / align_cameras(T_est, T_true)[0] - 1.0)


def size_figures(res: Path, scale_err: float | None) -> dict:
    """pose.json's size correction: its ratio, which fit it is (symmetric or one-sided), its
    error against the scale's (``size_err``: ``ratio / (1 + scale_err) - 1``), and the scale's
    error left in the final poses (``final_scale_err``: ``(1 + scale_err) / ratio - 1`` where
    the correction is applied, else ``scale_err``)."""
    sized = read_json(res / "pose.json").get("size_correction") or {}
    k, applied = sized.get("ratio"), bool(sized.get("applied"))
    out = {
        "size_ratio": k,
        "size_fit": (sized.get("fit") or {}).get("fit"),
        "size_applied": applied,
    }
    if k is not None and scale_err is not None:
        out["size_err"] = k / (1.0 + scale_err) - 1.0
    if scale_err is not None:
        out["final_scale_err"] = (1.0 + scale_err) / k - 1.0 if applied else scale_err
    return out


def trust_figures(burial: dict, metrics: dict, prefix: str = "") -> dict:
    """The predicted error, the flag, and whether the depth interval holds the true depth."""
    interval = burial.get("burial_depth_interval_m")
    true_depth = (metrics.get("burial") or {}).get("depth_gt_m")
    covers = None
    if interval is not None and true_depth is not None:
        covers = bool(interval[0] <= true_depth <= interval[1])
    return {
        f"{prefix}predicted_err_m": burial.get("predicted_error_m"),
        f"{prefix}low_confidence": burial.get("low_confidence"),
        f"{prefix}interval_covers": covers,
    }


def burial_figures(metrics: dict, prefix: str = "") -> dict:
    b = metrics.get("burial") or {}
    err, ratio = b.get("depth_error_m"), b.get("ratio_error")
    return {
        f"{prefix}depth_err_m": None if err is None else abs(err),
        f"{prefix}ratio_err": None if ratio is None else abs(ratio),
        f"{prefix}ar_mssd": metrics["multiview"]["ar_mssd"],
    }


def registered_frames(res: Path) -> int:
    """Frames of cameras.json (0 where sfm failed or never ran): fewer than 3 cannot be
    aligned to the truth, and the object counts as unregistered."""
    cams = res / "cameras.json"
    return len(read_json(cams).get("frames", {})) if cams.exists() else 0


def score_object(args, dive: Path, spec, registry, conf) -> dict:
    res = args.work / "results" / dive.name / spec.object_id
    dive_obj = dive / spec.object_id
    row = {"dive": dive.name, "object": spec.object_id, "model": spec.model}
    burial = read_json(res / "burial.json") if (res / "burial.json").exists() else {}
    row["status"] = burial.get("status", "no burial.json")
    if (res / "masks.json").exists():
        masks = score_masks(dive_obj, res / "masks", res / "masks.json", res / "cameras.json")
        row["dice"] = masks["dice"]
    n_images = len(list((res / "images").glob("*.png")))  # not .snakemake_timestamp
    row["registered"] = 0.0
    registered = registered_frames(res)
    if (res / "cloud_object.ply").exists() and registered >= 3:
        scene = build_scene(spec, registry[spec.model])
        rec = score_reconstruction(res, dive_obj, scene, n_images)
        row.update({k: v for k, v in rec.items() if k != "model"})
    elif n_images:
        row["registered"] = registered / n_images
    if (res / "scale.json").exists():
        row["scale_err"] = scale_error(res, dive_obj)
    if (res / "pose.json").exists():
        row.update(size_figures(res, row.get("scale_err")))
    if (res / "metrics.json").exists():
        metrics = read_json(res / "metrics.json")
        row.update(burial_figures(metrics))
        row.update(trust_figures(burial, metrics))
        row["mono_ar_mssd"] = metrics["monocular"]["top1"]["ar_mssd"]
        if row["status"] == "ok":
            cad = cad_for({"cad_model": spec.model, "cad_path": ""})
            no_icp = without_icp(res, dive_obj, cad, conf)
            row.update(burial_figures(no_icp, "noicp_"))
            row.update(trust_figures(read_json(res / "no_icp" / "burial.json"), no_icp, "noicp_"))
            if row.get("scale_err") is not None:
                true_scale = with_true_scale(res, dive_obj, cad, conf, row["scale_err"])
                row.update(burial_figures(true_scale, "true_scale_"))
    return row


def mean(rows: list[dict], key: str, fail_value: float | None = None) -> str:
    vals = [r.get(key) for r in rows]
    if fail_value is not None:
        vals = [fail_value if v is None else v for v in vals]
    vals = [v for v in vals if v is not None]
    return f"{np.mean(vals):.4f} (n={len(vals)})" if vals else "-"


def trust_report(rows: list[dict], prefix: str = "") -> dict:
    """Flags against errors: recall of errors > 10 cm, flagged objects with errors < 5 cm,
    the unflagged objects' mean and largest error (objects that failed count as flagged),
    and the share of depth intervals that hold the true depth (nominal: burial.interval_z)."""
    err = [(r.get(f"{prefix}depth_err_m"), r.get(f"{prefix}low_confidence")) for r in rows]
    err = [(e, bool(f)) for e, f in err if e is not None]
    big = [f for e, f in err if e > 0.10]
    flagged = [e for e, f in err if f]
    kept = [e for e, f in err if not f]
    covers = [
        r[f"{prefix}interval_covers"] for r in rows if r.get(f"{prefix}interval_covers") is not None
    ]
    return {
        f"{prefix}n_flagged": f"{len(flagged)}/{len(err)}",
        f"{prefix}recall_err_above_10cm": f"{sum(big)}/{len(big)}",
        f"{prefix}flagged_err_below_5cm": f"{sum(e < 0.05 for e in flagged)}/{len(flagged)}",
        f"{prefix}mean_depth_err_unflagged_m": f"{np.mean(kept):.4f} (n={len(kept)})"
        if kept
        else "-",
        f"{prefix}max_depth_err_unflagged_m": f"{max(kept):.4f}" if kept else "-",
        f"{prefix}interval_coverage": f"{sum(covers)}/{len(covers)}",
    }


def report(rows: list[dict]) -> dict:
    n = len(rows)
    ok = [r for r in rows if r["status"] == "ok"]

    def count(key, test):
        return f"{sum(1 for r in rows if r.get(key) is not None and test(r[key]))}/{n}"

    return {
        "objects": n,
        "status_ok": f"{len(ok)}/{n}",
        "registered_90": count("registered", lambda v: v >= 0.9),
        "cam_rms_below_1pct": count("cam_rms", lambda v: v < 0.01),
        "focal_within_2pct": count("focal_err", lambda v: v < 0.02),
        "focal_within_1pct": count("focal_err", lambda v: v <= 0.01),
        "mean_focal_err": mean(rows, "focal_err"),
        "mean_abs_k1_err": mean([{"k": abs(r["k1_err"])} for r in rows if "k1_err" in r], "k"),
        "mean_ray_med_px": mean(rows, "ray_med_px"),
        "max_ray_max_px": max(
            (r["ray_max_px"] for r in rows if r.get("ray_max_px") is not None), default=None
        ),
        "reproj_below_1px": count("reproj_px", lambda v: v < 1.0),
        "dense_ratio_20": count("dense_ratio", lambda v: v >= 20),
        "dense_med_below_1pct": count("dense_med", lambda v: v < 0.01),
        "coverage_70": count("coverage", lambda v: v >= 0.7),
        "precision_90": count("precision", lambda v: v >= 0.9),
        "recall_80": count("recall", lambda v: v >= 0.8),
        "mean_precision": mean(rows, "precision"),
        "mean_recall": mean(rows, "recall"),
        "precision_90_cameras_only": count("precision_cam", lambda v: v >= 0.9),
        "mean_precision_cameras_only": mean(rows, "precision_cam"),
        "mean_recall_cameras_only": mean(rows, "recall_cam"),
        "mean_refine_deg": mean(rows, "refine_deg"),
        "mean_dice": mean(rows, "dice", 0.0),
        "mean_depth_err_m": mean(ok, "depth_err_m"),
        "mean_ratio_err": mean(ok, "ratio_err"),
        "mean_ar_mssd_final": mean(rows, "ar_mssd", 0.0),
        "mean_ar_mssd_monocular": mean(rows, "mono_ar_mssd", 0.0),
        "noicp_mean_depth_err_m": mean(ok, "noicp_depth_err_m"),
        "noicp_mean_ratio_err": mean(ok, "noicp_ratio_err"),
        "noicp_mean_ar_mssd_final": mean(ok, "noicp_ar_mssd"),
        "max_depth_err_m": max(
            (r["depth_err_m"] for r in ok if r.get("depth_err_m") is not None), default=None
        ),
        "icp_worse_than_noicp_by_2cm": sum(
            1
            for r in ok
            if r.get("depth_err_m") is not None
            and r.get("noicp_depth_err_m") is not None
            and r["depth_err_m"] > r["noicp_depth_err_m"] + 0.02
        ),
        "true_scale_mean_depth_err_m": mean(ok, "true_scale_depth_err_m"),
        "true_scale_max_depth_err_m": max(
            (
                r["true_scale_depth_err_m"]
                for r in ok
                if r.get("true_scale_depth_err_m") is not None
            ),
            default=None,
        ),
        "true_scale_mean_ar_mssd_final": mean(ok, "true_scale_ar_mssd"),
        "median_abs_scale_err": median_abs(rows, "scale_err", 50),
        "p90_abs_scale_err": median_abs(rows, "scale_err", 90),
        "median_abs_final_scale_err": median_abs(rows, "final_scale_err", 50),
        "p90_abs_final_scale_err": median_abs(rows, "final_scale_err", 90),
        **trust_report(ok),
        **trust_report(ok, "noicp_"),
    }


def median_abs(rows: list[dict], key: str, q: float) -> float | None:
    vals = [abs(r[key]) for r in rows if r.get(key) is not None]
    return float(np.percentile(vals, q)) if vals else None


COLUMNS = [
    "dive", "object", "model", "status", "registered", "cam_rms", "focal_err", "k1_err",
    "ray_max_px", "reproj_px",
    "dense_ratio", "dense_med", "coverage", "precision", "recall", "precision_cam", "refine_deg",
    "dice", "depth_err_m",
    "noicp_depth_err_m", "ratio_err", "ar_mssd", "noicp_ar_mssd", "mono_ar_mssd", "scale_err",
    "predicted_err_m", "low_confidence", "true_scale_depth_err_m", "true_scale_ar_mssd",
]  # fmt: skip


def fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3f}"
    return "-" if v is None else str(v)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-9")
    parser.add_argument("--difficulty", default="normal")
    parser.add_argument(
        "--lens", default="rov", help="rov (wide-angle, distorted), wide or pinhole"
    )
    parser.add_argument("--objects", type=int, default=2, help="objects per dive")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=540)
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--score-only", action="store_true", help="score the files in --work")
    parser.add_argument(
        "--forcerun", nargs="+", default=None, help="rules to rerun with what follows them"
    )
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    args.work = args.work.resolve()
    args.work.mkdir(parents=True, exist_ok=True)
    dives = generate(args)
    if not args.score_only:
        print(f"workflow: {run_workflow(args, dives):.0f} s on {args.cores} cores", flush=True)
    conf = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    registry = load_registry()
    rows = []
    print("\t".join(COLUMNS))
    for seed, dive in zip(parse_seeds(args.seeds), dives, strict=True):
        specs = plan_dive(
            seed, args.objects, args.difficulty, args.frames, args.width, args.height,
            lens=args.lens,
        )  # fmt: skip
        for spec in specs:
            rows.append(score_object(args, dive, spec, registry, conf))
            print("\t".join(fmt(rows[-1].get(c)) for c in COLUMNS), flush=True)
    summary = report(rows)
    print(json.dumps(summary, indent=1))
    out = args.json or args.work / f"{dive_name(args, 0).rsplit('-s', 1)[0]}.json"
    write_json(out, {"run": provenance(args), "rows": rows, **summary})


def provenance(args, script: str = "benchmarks/eval_workflow.py") -> dict:
    """How the figures were made: the script, its arguments, the commit, the date."""
    commit = subprocess.run(
        ["git", "describe", "--always", "--dirty"], cwd=REPO, capture_output=True, text=True
    ).stdout.strip()
    argv = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    return {"script": script, "args": argv, "commit": commit,
            "date": time.strftime("%Y-%m-%d")}  # fmt: skip


if __name__ == "__main__":
    main()
