"""Monocular coarse pose on synthetic dives: BOP average recalls of the H hypotheses per frame.

Every frame of every object is one instance, scored with the project's metrics
(``poseidon.evaluate.bop``: VSD with the seafloor hiding the buried part, MSSD, MSPD, the labelled
K). Inputs are what coarse_pose would get with a perfect segmenter and SfM: the frames with the
HUD inpainted as the preprocess stage does, the true visible masks and the true intrinsics.
Top-1 is the first hypothesis; best-of-H the one of lowest MSSD. Prints per seed, the mean
over seeds, and barrels, smoke floats and munitions apart, next to the paper's monocular
FoundPose row on real footage (Table 2: AR_VSD 0.200, AR_MSSD 0.293, AR_MSPD 0.457).

    .venv/bin/python benchmarks/eval_coarse_pose.py --difficulty normal hard --seeds 0-9
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from poseidon.core.io import read_json, write_json
from poseidon.evaluate import bop as ev
from poseidon.evaluate.evaluate import PoseScorer
from poseidon.geometry.transforms import make_T
from poseidon.inputs.cad import load_registry
from poseidon.pose import coarse_pose as cp
from poseidon.pose.templates import ensure_templates, load_templates, make_extractor
from poseidon.reconstruct.preprocess import inpaint
from poseidon.synth import generate_dive

PAPER = {"ar_vsd": 0.200, "ar_mssd": 0.293, "ar_mspd": 0.457}
MUNITIONS = {"depth_charge", "mousetrap"}
METRICS = ("ar_vsd", "ar_mssd", "ar_mspd")


def seeds(text: str) -> list[int]:
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in text.split(",")]


def instance_recalls(errors: dict, diameter: float, width: int) -> dict:
    """Each metric's AR of one instance (the mean over the BOP thresholds)."""
    return {
        "ar_vsd": ev.ar_vsd(np.array([errors["vsd"]])),
        "ar_mssd": ev.ar_mssd([errors["mssd_m"]], diameter),
        "ar_mspd": ev.ar_mspd([errors["mspd_px"]], width),
    }


def object_hypotheses(obj: Path, gt: dict, tset, extractor, conf: dict, overlay) -> tuple:
    """hypotheses.json-like dict of one synthetic object, and seconds per frame."""
    K = np.asarray(gt["K"], float)
    frames = {}
    refiner = cp.make_refiner(tset, conf)
    t0 = time.perf_counter()
    for stem in sorted(gt["frames"]):
        bgr = cv2.imread(str(obj / "frames" / f"{stem}.jpg"))
        if overlay is not None:
            bgr = inpaint(bgr, overlay)
        mask = cv2.imread(str(obj / "gt_masks" / f"{stem}.png"), cv2.IMREAD_GRAYSCALE) > 0
        if mask.sum() < cp.make_conf(conf)["min_mask_px"]:
            continue
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        frames[stem] = cp.estimate_frame(rgb, mask, K, tset, extractor, conf, refiner)
    seconds = (time.perf_counter() - t0) / max(len(frames), 1)
    if refiner is not None:
        refiner.close()
    return {"frames": frames}, seconds


def evaluate_object(obj: Path, cad, tset, extractor, conf: dict, overlay) -> dict:
    """Per-frame recalls of the top-1 and best-of-H hypotheses of one object."""
    gt = read_json(obj / "gt.json")
    hyps, seconds = object_hypotheses(obj, gt, tset, extractor, conf, overlay)
    scorer = PoseScorer(cad, gt["K"], gt["width"], gt["height"])
    top1, best = [], []
    for stem, entry in sorted(gt["frames"].items()):
        T_gt = np.asarray(entry["T_obj2cam"], float)
        T_floor = np.asarray(entry["T_floor2cam"], float)
        errs = [
            scorer.errors(make_T(h["R"], h["t"]), T_gt, T_floor)
            for h in hyps["frames"].get(stem, [])
        ] or [scorer.errors(None, T_gt)]
        top1.append(instance_recalls(errs[0], cad.diameter_bop_m, gt["width"]))
        chosen = min(errs, key=lambda e: e["mssd_m"])
        best.append(instance_recalls(chosen, cad.diameter_bop_m, gt["width"]))
    scorer.renderer.close()
    return {
        "object": obj.name,
        "model": cad.name,
        "orientation": gt.get("orientation_class"),
        "burial_ratio": gt.get("burial_ratio"),
        "seconds_per_frame": seconds,
        "top1": top1,
        "best_of_h": best,
    }


def pooled(objects: list[dict], which: str) -> dict:
    """AR of each metric over all frames of ``objects`` (NaN when there are none)."""
    rows = [r for o in objects for r in o[which]]
    return {k: float(np.mean([r[k] for r in rows])) if rows else float("nan") for k in METRICS}


def group(model: str) -> str:
    return "munitions" if model in MUNITIONS else model + "s"


def run(args) -> dict:
    registry = load_registry()
    work = Path(args.work)
    tconf = {"backend": args.backend}
    conf = {"contour_iterations": 0} if args.no_refine else {}
    results = {"backend": args.backend, "coarse_pose": conf, "difficulties": {}}
    extractors = {}
    for difficulty in args.difficulty:
        per_seed = {}
        for seed in seeds(args.seeds):
            dive = work / "dives" / f"{difficulty}-s{seed}-o{args.objects}-f{args.frames}"
            if not (dive / "objects.csv").is_file():
                generate_dive(dive, seed, args.objects, difficulty, args.frames)
            overlay = cv2.imread(str(dive / "overlay.png"), cv2.IMREAD_GRAYSCALE) > 127
            objects = []
            for obj in sorted(p for p in dive.iterdir() if (p / "gt.json").is_file()):
                cad = registry[read_json(obj / "gt.json")["cad_model"]]
                folder, _ = ensure_templates(cad, tconf, work / "templates")
                tset = load_templates(folder)
                ext = extractors.setdefault(args.backend, make_extractor(tset.conf))
                res = evaluate_object(obj, cad, tset, ext, conf, overlay)
                objects.append(res)
                t, b = pooled([res], "top1"), pooled([res], "best_of_h")
                print(
                    f"{difficulty} seed {seed} {res['object']:16s} {res['orientation']:11s} "
                    f"burial {res['burial_ratio']:.2f}  top-1 "
                    + _fmt(t)
                    + "  best-of-H "
                    + _fmt(b)
                    + f"  {res['seconds_per_frame']:.2f} s/frame",
                    flush=True,
                )
            per_seed[seed] = objects
        results["difficulties"][difficulty] = summarise(per_seed)
    return results


def _fmt(ar: dict) -> str:
    return " ".join(f"{ar[k]:.3f}" for k in METRICS)


def summarise(per_seed: dict[int, list[dict]]) -> dict:
    """Per seed, mean over seeds, and per object group (pooled over the seeds' frames)."""
    out = {"per_seed": {}, "groups": {}}
    for seed, objects in per_seed.items():
        out["per_seed"][seed] = {w: pooled(objects, w) for w in ("top1", "best_of_h")}
    for w in ("top1", "best_of_h"):
        out[f"mean_{w}"] = {
            k: float(np.nanmean([s[w][k] for s in out["per_seed"].values()])) for k in METRICS
        }
    everything = [o for objects in per_seed.values() for o in objects]
    for name in sorted({group(o["model"]) for o in everything}):
        members = [o for o in everything if group(o["model"]) == name]
        out["groups"][name] = {
            "n_objects": len(members),
            "n_frames": sum(len(o["top1"]) for o in members),
            **{w: pooled(members, w) for w in ("top1", "best_of_h")},
        }
    out["seconds_per_frame"] = float(np.mean([o["seconds_per_frame"] for o in everything]))
    out["objects"] = [
        {k: v for k, v in o.items() if k not in ("top1", "best_of_h")}
        | {"top1": pooled([o], "top1"), "best_of_h": pooled([o], "best_of_h")}
        for o in everything
    ]
    return out


def report(results: dict) -> None:
    head = "AR_VSD AR_MSSD AR_MSPD"
    print(
        f"\nbackend {results['backend']}; paper monocular FoundPose (real footage): "
        + _fmt(PAPER)
        + f"  ({head})"
    )
    for difficulty, res in results["difficulties"].items():
        print(f"\n{difficulty}: {head} per seed, top-1 | best-of-H")
        for seed, r in res["per_seed"].items():
            print(f"  seed {seed:>2}: {_fmt(r['top1'])} | {_fmt(r['best_of_h'])}")
        print(f"  mean   : {_fmt(res['mean_top1'])} | {_fmt(res['mean_best_of_h'])}")
        for name, g in res["groups"].items():
            print(
                f"  {name:12s} ({g['n_objects']} objects, {g['n_frames']} frames): "
                f"{_fmt(g['top1'])} | {_fmt(g['best_of_h'])}"
            )
        ok = all(res["mean_top1"][k] >= PAPER[k] for k in METRICS)
        print(
            f"  top-1 mean {'reaches' if ok else 'does not reach'} the paper's row; "
            f"{res['seconds_per_frame']:.2f} s per frame"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--difficulty", nargs="+", default=["normal"])
    parser.add_argument("--seeds", default="0-9", help="e.g. 0-9 or 0,3,5")
    parser.add_argument("--objects", type=int, default=3, help="objects per dive")
    parser.add_argument("--frames", type=int, default=10, help="frames per object")
    parser.add_argument("--backend", default="silhouette")
    parser.add_argument("--no-refine", action="store_true", help="PnP poses only")
    parser.add_argument("--work", default="/tmp/poseidon-eval-coarse-pose")
    parser.add_argument("--out", default=None, help="JSON file for every number")
    args = parser.parse_args()
    results = run(args)
    report(results)
    if args.out:
        write_json(args.out, results)


if __name__ == "__main__":
    main()
