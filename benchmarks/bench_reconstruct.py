"""Time and peak memory of sfm, undistort, dense and segment_cloud, and how sfm grows with the
clip.

One synthetic 80-frame 1280x720 clip (normal difficulty) is rendered and preprocessed; its first
40 frames go through the four stages (segment_cloud on the true masks), and sfm also runs on
the first 20 and all 80 frames. Each run is a fresh process, so its peak resident memory is its
own.

    .venv/bin/python benchmarks/bench_reconstruct.py --threads 2
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

from poseidon.core.io import write_json
from poseidon.reconstruct import dense, segment_cloud, sfm, undistort
from poseidon.reconstruct.preprocess import preprocess_images
from poseidon.synth import generate_dive

sys.path.insert(0, str(Path(__file__).parent))

from eval_reconstruct import true_masks  # noqa: E402


def _run(stage: str, args: dict, queue) -> None:
    """Child process: run one stage, report wall time and peak RSS."""
    start = time.perf_counter()
    out = args["out"]
    und = out / "undistorted"
    if stage == "sfm":
        sfm.run(
            conf=args["conf"], images=args["images"], model=out / "sfm", report=out / "sfm.json"
        )
    elif stage == "undistort":
        undistort.run(
            model=out / "sfm",
            report=out / "sfm.json",
            images=args["images"],
            undistorted=und / "images",
            sparse=und / "sparse",
            cameras=out / "cameras.json",
            conf={"num_threads": args["conf"]["num_threads"]},
        )
    elif stage == "dense":
        dense.run(
            conf=args["conf"],
            model=und / "sparse",
            images=und / "images",
            cameras=out / "cameras.json",
            cloud=out / "dense.ply",
            report=out / "dense.json",
        )
    else:
        segment_cloud.run(
            conf=args["conf"],
            cloud=out / "dense.ply",
            dense=out / "dense.json",
            cameras=out / "cameras.json",
            masks=args["masks"],
            masks_dir=out / "gt_masks",
            object=out / "cloud_object.ply",
            floor=out / "cloud_floor.ply",
            report=out / "cloud_segmentation.json",
        )
    wall = time.perf_counter() - start
    queue.put((wall, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0))


def measure(stage: str, run=None, **args) -> tuple[float, float]:
    """(seconds, peak MiB) of one stage in a fresh process; ``run(stage, args, queue)``, this
    module's ``_run`` by default, runs it there and puts the two figures on the queue."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=run or _run, args=(stage, args, queue))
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
    parser.add_argument(
        "--threaded-too",
        action="store_true",
        help="sfm also with sfm.deterministic false (threaded matching and mapping)",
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
        if args.threaded_too:
            threaded = {**conf, "deterministic": False}
            t_s, t_mib = measure("sfm", conf=threaded, images=images, out=root / f"threaded{n}")
            rows.append({"stage": "sfm threaded", "frames": n, "seconds": t_s, "peak_mib": t_mib})
            print(f"sfm threaded {n} frames: {t_s:.1f} s, {t_mib:.0f} MiB", flush=True)
        if n != 40 or args.sfm_only:
            continue
        for stage in ("undistort", "dense"):
            seconds, mib = measure(stage, conf=conf, images=images, out=out)
            rows.append({"stage": stage, "frames": n, "seconds": seconds, "peak_mib": mib})
            print(f"{stage} {n} frames: {seconds:.1f} s, {mib:.0f} MiB", flush=True)
        masks = true_masks(obj, out / "cameras.json", out / "gt_masks")
        seconds, mib = measure("segment_cloud", conf=conf, out=out, masks=masks)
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
