"""Can structure-from-motion use the synthetic clips? Fraction of frames COLMAP registers.

For each seed: one object of a synthetic dive, its HUD inpainted away (Telea, as the
preprocess stage does), then pycolmap's default pipeline in-process: SIFT extraction with one
shared camera of unknown focal length, sequential matching in time order, incremental mapping.
Prints, per seed, the fraction of frames in the largest model and its focal length against the
true one, then the mean. Target for normal clips: at least 90 % registered.

    .venv/bin/python benchmarks/synth_sfm_registration.py --seeds 10 [--width 960 --height 540]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pycolmap

from poseidon.synth import generate_dive


def inpaint_frames(obj_dir: Path, overlay: np.ndarray, out_dir: Path) -> list[str]:
    """Frames with the burned-in overlay inpainted, written to ``out_dir``; their names."""
    out_dir.mkdir(parents=True)
    names = []
    for path in sorted((obj_dir / "frames").iterdir()):
        img = cv2.imread(str(path))
        cv2.imwrite(str(out_dir / path.name), cv2.inpaint(img, overlay, 3, cv2.INPAINT_TELEA))
        names.append(path.name)
    return names


def register(image_dir: Path, names: list[str], work: Path) -> tuple[int, float | None]:
    """Images registered in the largest COLMAP model and its focal length (pixels)."""
    database = work / "database.db"
    pycolmap.extract_features(
        database, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE
    )
    pycolmap.match_sequential(database)
    (work / "sparse").mkdir()
    models = pycolmap.incremental_mapping(database, image_dir, work / "sparse")
    if not models:
        return 0, None
    best = max(models.values(), key=lambda r: r.num_reg_images())
    camera = next(iter(best.cameras.values()))
    return best.num_reg_images(), float(camera.focal_length)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="number of seeds (clips)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--frames", type=int, default=None, help="default: drawn (30-60)")
    parser.add_argument("--difficulty", default="normal")
    args = parser.parse_args()
    pycolmap.logging.minloglevel = 2

    fractions = []
    print("seed  model         frames  registered  fraction  focal_px(est/true)  seconds")
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            start = time.perf_counter()
            dive = generate_dive(
                tmp / "dive",
                seed,
                n_objects=1,
                difficulty=args.difficulty,
                n_frames=args.frames,
                width=args.width,
                height=args.height,
            )
            obj_dir = next(p for p in dive.iterdir() if (p / "gt.json").is_file())
            gt = json.loads((obj_dir / "gt.json").read_text())
            overlay = cv2.imread(str(dive / "overlay.png"), cv2.IMREAD_GRAYSCALE)
            names = inpaint_frames(obj_dir, overlay, tmp / "images")
            n_reg, focal = register(tmp / "images", names, tmp)
            seconds = time.perf_counter() - start
        fraction = n_reg / len(names)
        fractions.append(fraction)
        focal_txt = f"{focal:7.1f}/{gt['K'][0][0]:7.1f}" if focal else "      -/-      "
        print(
            f"{seed:4d}  {gt['cad_model']:12s}  {len(names):6d}  {n_reg:10d}  {fraction:8.3f}"
            f"  {focal_txt:18s}  {seconds:7.1f}",
            flush=True,
        )
    print(
        f"mean fraction registered: {np.mean(fractions):.3f} over {len(fractions)} clips "
        f"({args.width}x{args.height}, {args.difficulty})"
    )


if __name__ == "__main__":
    main()
