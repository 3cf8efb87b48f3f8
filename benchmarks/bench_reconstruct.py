"""Time and peak memory of sfm, dense and segment_cloud, and how sfm grows with the clip.

One synthetic 80-frame 1280x720 clip (normal difficulty) is rendered and preprocessed; its first
40 frames go through the three stages, and sfm also runs on the first 20 and all 80 frames.
Each run is a fresh process, so its peak resident memory is its own.

    .venv/bin/python benchmarks/bench_reconstruct.py --threads 2
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import shutil
import tempfile
import time
from pathlib import Path

from poseidon import cloud, dense, sfm
from poseidon.io import write_json
from poseidon.preprocess import preprocess_images
from poseidon.synth import generate_dive


def _run(stage: str, args: dict, queue) -> None:
    """Child process: run one stage, report wall time and peak RSS."""
    start = time.perf_counter()
    if stage == "sfm":
        sfm.main(args["conf"], args["images"], args["out"] / "sfm", args["out"] / "cameras.json")
    elif stage == "dense":
        dense.main(args["conf"], args["out"] / "sfm", args["images"], args["out"] / "dense.ply")
    else:
        out = args["out"]
        cloud.main(
            args["conf"], out / "dense.ply", out / "cameras.json", out / "masks.json",
            args["masks"], out / "cloud_object.ply", out / "cloud_floor.ply",
            out / "cloud_segmentation.json",
        )  # fmt: skip
    wall = time.perf_counter() - start
    queue.put((wall, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0))


def measure(stage: str, **args) -> tuple[float, float]:
    """(seconds, peak MiB) of one stage in a fresh process."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_run, args=(stage, args, queue))
    proc.start()
    result = queue.get()
    proc.join()
    if proc.exitcode:
        raise RuntimeError(f"{stage} failed (exit code {proc.exitcode})")
    return result


def clip(images: Path, n: int, out: Path) -> Path:
    """The first ``n`` preprocessed frames in a folder of their own."""
    out.mkdir(parents=True)
    for path in sorted(images.iterdir())[:n]:
        shutil.copy(path, out / path.name)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--work", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument(
        "--sfm-only", action="store_true", help="only the sfm scaling (bench_workflow.py times all)"
    )
    args = parser.parse_args()
    root = args.work or Path(tempfile.mkdtemp(prefix="bench_reconstruct-"))
    dive = generate_dive(root / "dive", args.seed, n_objects=1, n_frames=80)
    obj = next(p for p in dive.iterdir() if p.is_dir())
    preprocess_images(obj / "frames", root / "images", dive / "overlay.png")
    # Sequential matching throughout, so the growth is that of the clip-length method (auto
    # would match every pair of the 20- and 40-frame clips).
    conf = {"num_threads": args.threads, "matching": "sequential"}
    rows = []
    for n in (20, 40, 80):
        out = root / f"clip{n}"
        images = clip(root / "images", n, out / "images")
        seconds, mib = measure("sfm", conf=conf, images=images, out=out)
        rows.append({"stage": "sfm", "frames": n, "seconds": seconds, "peak_mib": mib})
        print(f"sfm {n} frames: {seconds:.1f} s, {mib:.0f} MiB", flush=True)
        if n != 40 or args.sfm_only:
            continue
        seconds, mib = measure("dense", conf=conf, images=images, out=out)
        rows.append({"stage": "dense", "frames": n, "seconds": seconds, "peak_mib": mib})
        print(f"dense {n} frames: {seconds:.1f} s, {mib:.0f} MiB", flush=True)
        write_json(out / "masks.json", {"missing": []})
        seconds, mib = measure("segment_cloud", conf=conf, out=out, masks=obj / "gt_masks")
        rows.append({"stage": "segment_cloud", "frames": n, "seconds": seconds, "peak_mib": mib})
        print(f"segment_cloud {n} frames: {seconds:.1f} s, {mib:.0f} MiB", flush=True)
    sfm_s = {r["frames"]: r["seconds"] for r in rows if r["stage"] == "sfm"}
    growth = {"20_to_40": sfm_s[40] / sfm_s[20], "40_to_80": sfm_s[80] / sfm_s[40]}
    print("stage | frames | seconds | peak MiB")
    print("--- | --- | --- | ---")
    for r in rows:
        print(f"{r['stage']} | {r['frames']} | {r['seconds']:.1f} | {r['peak_mib']:.0f}")
    print(f"sfm time ratio 20->40: {growth['20_to_40']:.2f}, 40->80: {growth['40_to_80']:.2f}")
    if args.json:
        write_json(args.json, {"threads": args.threads, "rows": rows, "sfm_growth": growth})


if __name__ == "__main__":
    main()
