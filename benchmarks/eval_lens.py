"""The sfm stage's self-calibration of wide-angle, distorted lenses, scored against the truth.

The dives of eval_workflow.py (same seeds, objects, frames and size; ``--lens`` as the
generator's). Per object the frames are preprocessed once, then reconstructed with each camera
model (and focal-length prior) asked for, and scored: frames registered, camera centres after a
similarity fit, focal length, principal point and k1 errors, and the error of the whole lens:
the angle between the true and the estimated ray of each pixel of the frame, in pixels at the
true focal length (median and largest), after the rotation that best aligns the two bundles of
rays (a principal point off by d px turns every camera by about d / f rad, which the
reconstruction takes up in the camera orientations). That last figure is what the later
stages see, whatever trade-off between focal length, k1 and k2 the model settled on.

    .venv/bin/python benchmarks/eval_lens.py --seeds 0-4 --models RADIAL,SIMPLE_RADIAL,OPENCV \\
        --work /tmp/lens --json benchmarks/figures/eval_lens.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from eval_reconstruct import lens_figures  # noqa: E402
from eval_reconstruct import seeds as parse_seeds  # noqa: E402

from poseidon.core.io import read_json, write_json  # noqa: E402
from poseidon.geometry.align import alignment_rms  # noqa: E402
from poseidon.geometry.transforms import invert  # noqa: E402
from poseidon.reconstruct import sfm  # noqa: E402
from poseidon.reconstruct.preprocess import preprocess_images  # noqa: E402
from poseidon.synth import generate_dive, plan_dive  # noqa: E402


def camera_figures(report: dict, gt: dict, n_images: int) -> dict:
    stems = sorted(report["frames"])
    T_est = np.array([report["frames"][s]["T_cam2world"] for s in stems])
    T_true = np.array([invert(np.array(gt["frames"][s]["T_obj2cam"])) for s in stems])
    distance = float(np.linalg.norm(T_true[:, :3, 3], axis=1).mean())
    return {
        "registered": len(stems) / n_images,
        "cam_rms": alignment_rms(T_est[:, :3, 3], T_true[:, :3, 3]) / distance,
        "reproj_px": report["reprojection_error_px"],
    }


def run_object(
    work: Path,
    dive: Path,
    spec,
    model: str,
    factor: float,
    threads: int,
    rerun: bool = True,
    extra: dict | None = None,
    known_pp: bool = False,
) -> dict:
    obj = dive / spec.object_id
    images = work / "images"
    if not images.exists():
        preprocess_images(obj / "frames", images, dive / "overlay.png")
    n_images = len(list(images.glob("*.png")))
    gt = read_json(obj / "gt.json")
    tag = "".join(f"-{k}={v}" for k, v in sorted((extra or {}).items()))
    tag += "-known_pp" if known_pp else ""
    camera = None
    if known_pp:
        lens = gt["camera"]["params"]
        camera = {"model": model, "principal_point": lens[2:4]}
    out = work / f"{model}-{factor:g}{tag}"
    conf = {"camera_model": model, "focal_length_factor": factor, "num_threads": threads}
    conf.update(extra or {})
    row = {"object": spec.object_id, "cad": spec.model, "camera_model": model + tag}
    row["factor"] = factor
    if rerun or not (out / "sfm.json").exists():
        t = time.perf_counter()
        sfm.run(conf=conf, images=images, model=out / "sfm", report=out / "sfm.json", camera=camera)
        write_json(out / "time.json", {"sfm_s": time.perf_counter() - t})
    timing = out / "time.json"
    row.update(read_json(timing) if timing.exists() else {"sfm_s": None})
    report = read_json(out / "sfm.json")
    row["status"] = report["status"]
    if report["status"] == "ok":
        row.update(camera_figures(report, gt, n_images))
        row.update(lens_figures(report["camera"], gt))
    return row


def summary(rows: list[dict]) -> dict:
    out = {}
    for key in sorted({(r["camera_model"], r["factor"]) for r in rows}):
        sel = [r for r in rows if (r["camera_model"], r["factor"]) == key]
        ok = [r for r in sel if r["status"] == "ok"]

        def med(name, rows=ok):
            return float(np.median([abs(r[name]) for r in rows])) if rows else None

        out[f"{key[0]} x{key[1]:g}"] = {
            "n": len(sel),
            "failed": len(sel) - len(ok),
            "registered_min": min((r["registered"] for r in ok), default=None),
            "focal_err_median": med("focal_err"),
            "focal_err_max": max((abs(r["focal_err"]) for r in ok), default=None),
            "focal_within_1pct": sum(abs(r["focal_err"]) <= 0.01 for r in ok),
            "k1_err_median": med("k1_err"),
            "pp_err_px_median": med("pp_err_px"),
            "ray_med_px_median": med("ray_med_px"),
            "ray_max_px_median": med("ray_max_px"),
            "ray_max_px_max": max((r["ray_max_px"] for r in ok), default=None),
            "cam_rms_max": max((r["cam_rms"] for r in ok), default=None),
            "sfm_s_mean": float(np.mean([r["sfm_s"] for r in sel if r["sfm_s"] is not None]))
            if any(r["sfm_s"] is not None for r in sel)
            else None,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-4")
    parser.add_argument("--difficulty", default="normal")
    parser.add_argument("--lens", default="rov")
    parser.add_argument("--objects", type=int, default=2)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=540)
    parser.add_argument("--models", default="RADIAL")
    parser.add_argument("--factors", default="1.2", help="focal-length priors (x the width)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--sfm", default="{}", help="more sfm settings, as JSON")
    parser.add_argument(
        "--known-pp",
        action="store_true",
        help="give sfm the true principal point (dive.yaml's camera: {principal_point})",
    )
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--score-only", action="store_true", help="score the files in --work")
    args = parser.parse_args()
    rows = []
    for seed in parse_seeds(args.seeds):
        suffix = "" if args.lens == "rov" else f"-{args.lens}"
        name = f"eval-{args.difficulty}{suffix}-s{seed}"
        dive = args.work / "dives" / name
        if not (dive / "dive.yaml").exists():
            generate_dive(
                dive, seed, args.objects, args.difficulty, args.frames, args.width, args.height,
                name=name, lens=args.lens,
            )  # fmt: skip
        specs = plan_dive(
            seed, args.objects, args.difficulty, args.frames, args.width, args.height,
            lens=args.lens,
        )  # fmt: skip
        for spec in specs:
            for model in args.models.split(","):
                for factor in (float(f) for f in args.factors.split(",")):
                    work = args.work / "lens" / name / spec.object_id
                    row = run_object(
                        work, dive, spec, model, factor, args.threads, not args.score_only,
                        json.loads(args.sfm), args.known_pp,
                    )  # fmt: skip
                    row = {"seed": seed, **row}
                    rows.append(row)
                    print(json.dumps(row), flush=True)
    result = {"args": {k: str(v) for k, v in vars(args).items()}, "summary": summary(rows)}
    result["rows"] = rows
    print(json.dumps(result["summary"], indent=1))
    if args.json:
        write_json(args.json, result)


if __name__ == "__main__":
    main()
