"""Timings of the templates and coarse_pose stages on this machine, for both feature backends.

Onboarding: the full template set of one CAD model (the config's settings: 57 viewpoints x 14
in-plane rotations, 420 px crops), built from nothing; then a second object of the same model
asks for its set and gets the first one back (zero onboarding). Inference: seconds per frame
of coarse_pose on a synthetic one-object dive (true masks and intrinsics), after a warm-up
frame. DINOv2 is timed with random weights of the real ViT-S/14-with-registers shape: the
weights change the numbers it computes, not how long it takes (none can be downloaded here).

    .venv/bin/python benchmarks/bench_pose.py --backends silhouette dinov2
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

from poseidon.core.io import read_json
from poseidon.inputs.cad import load_registry
from poseidon.inputs.models import save_random_dinov2
from poseidon.pose import coarse_pose as cp
from poseidon.pose.templates import ensure_templates, load_templates, make_extractor
from poseidon.synth import generate_dive

REPO = Path(__file__).resolve().parents[1]


def random_vits14_reg(folder: Path) -> Path:
    """DINOv2 ViT-S/14 with registers, random weights, saved like a fetched model."""
    if (folder / "config.json").is_file():
        return folder
    return save_random_dinov2(
        folder,
        hidden_size=384,
        num_hidden_layers=12,
        num_attention_heads=6,
        patch_size=14,
        image_size=518,
        num_register_tokens=4,
    )


def templates_conf(backend: str, work: Path, n_templates: int | None) -> dict:
    """The config's templates section with ``backend``; fewer viewpoints if asked."""
    section = yaml.safe_load((REPO / "config/config.yaml").read_text())["templates"]
    conf = {**section, "backend": backend}
    if backend == "dinov2":
        folder = random_vits14_reg(work / "models" / "dinov2-vits14-reg-random")
        conf["dinov2"] = {**section["dinov2"], "models": {"dinov2": str(folder)}}
    if n_templates:
        conf["n_viewpoints"] = max(1, n_templates // conf["n_inplane"])
    return conf


def time_inference(tset, extractor, dive: Path, n_frames: int) -> float:
    obj = next(p for p in sorted(dive.iterdir()) if (p / "gt.json").is_file())
    gt = read_json(obj / "gt.json")
    K = np.asarray(gt["K"], float)
    refiner = cp.make_refiner(tset)
    times = []
    for stem in sorted(gt["frames"])[: n_frames + 1]:
        rgb = cv2.cvtColor(cv2.imread(str(obj / "frames" / f"{stem}.jpg")), cv2.COLOR_BGR2RGB)
        mask = cv2.imread(str(obj / "gt_masks" / f"{stem}.png"), cv2.IMREAD_GRAYSCALE) > 0
        t = time.perf_counter()
        cp.estimate_frame(rgb, mask, K, tset, extractor, None, refiner)
        times.append(time.perf_counter() - t)
    if refiner is not None:
        refiner.close()
    return float(np.mean(times[1:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["silhouette", "dinov2"])
    parser.add_argument("--model", default="barrel")
    parser.add_argument("--frames", type=int, default=8, help="frames timed per backend")
    parser.add_argument(
        "--templates",
        type=int,
        default=None,
        help="fewer templates (onboarding is then not the full set)",
    )
    parser.add_argument("--work", default="/tmp/poseidon-bench-pose")
    args = parser.parse_args()
    work = Path(args.work)
    cad = load_registry()[args.model]
    dive = work / "dive"
    if not (dive / "objects.csv").is_file():
        generate_dive(dive, seed=3, n_objects=1, n_frames=args.frames + 1, models=[args.model])
    print(f"{os.cpu_count()} CPU cores, load average {os.getloadavg()[0]:.1f}")
    for backend in args.backends:
        conf = templates_conf(backend, work, args.templates)
        root = work / "templates" / backend
        shutil.rmtree(root, ignore_errors=True)
        t = time.perf_counter()
        folder, built = ensure_templates(cad, conf, root)
        onboarding = time.perf_counter() - t
        t = time.perf_counter()
        again, built_again = ensure_templates(cad, conf, root)
        second = time.perf_counter() - t
        assert built and not built_again and again == folder
        tset = load_templates(folder)
        timing = tset.meta["timing"]
        print(
            f"{backend}: onboarding {tset.meta['n_templates']} templates of {cad.name}: "
            f"{onboarding:.1f} s (render {timing['render_s']:.1f}, describe "
            f"{timing['describe_s']:.1f}, PCA/words/tf-idf {timing['index_s']:.1f}); "
            f"second object of the same model: {second:.3f} s (set reused)"
        )
        per_frame = time_inference(tset, make_extractor(tset.conf), dive, args.frames)
        print(f"{backend}: coarse_pose {per_frame:.2f} s per frame ({args.frames} frames)")


if __name__ == "__main__":
    main()
