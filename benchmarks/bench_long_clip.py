"""Peak memory and time of frames, preprocess and sfm on a long clip (default 1000 frames).

One synthetic clip of ``--frames`` small frames is rendered; the three stages run as the
workflow runs them (frames with the config's ``max_frames`` cap, then preprocess and sfm on
what it kept), each in a fresh process, so its peak resident memory is its own; "imports" is
such a process that runs nothing (the libraries' share of every figure).

    .venv/bin/python benchmarks/bench_long_clip.py --json benchmarks/figures/bench_long_clip.json
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import yaml

from poseidon.core.io import read_json, write_json
from poseidon.inputs.dive import load_dive
from poseidon.reconstruct import frames, preprocess, sfm
from poseidon.synth import generate_dive

sys.path.insert(0, str(Path(__file__).parent))

from bench_reconstruct import measure  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _run(stage: str, args: dict, queue) -> None:
    """Child process: one stage; wall time and peak RSS back through ``queue``."""
    start = time.perf_counter()
    out = args["out"]
    if stage == "imports":
        pass
    elif stage == "frames":
        frames.run(
            manifest=out / "input.json", images=out / "images_raw", report=out / "frames.json",
            conf=args["conf"]["frames"],
        )  # fmt: skip
    elif stage == "preprocess":
        preprocess.run(
            raw=out / "images_raw", dive_overlay=[], images=out / "images",
            report=out / "preprocess.json", overlay=out / "overlay_mask.png",
            conf=args["conf"]["preprocess"],
        )  # fmt: skip
    else:
        sfm.run(
            conf={**args["conf"]["sfm"], "num_threads": args["threads"]}, images=out / "images",
            model=out / "sfm", report=out / "sfm.json",
        )  # fmt: skip
    wall = time.perf_counter() - start
    queue.put((wall, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=180)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--work", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    root = args.work or Path(tempfile.mkdtemp(prefix="bench_long_clip-"))
    t = time.perf_counter()
    if not (root / "dive" / "dive.yaml").exists():
        generate_dive(
            root / "dive", args.seed, n_objects=1, n_frames=args.frames, width=args.width,
            height=args.height, name="long",
        )  # fmt: skip
    print(f"rendered {args.frames} frames in {time.perf_counter() - t:.0f} s", flush=True)
    dive = load_dive(root / "dive")
    (obj,) = dive.objects.values()
    out = root / "out"
    out.mkdir(exist_ok=True)
    write_json(out / "input.json", obj.manifest())
    conf = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    rows = []
    for stage in ("imports", "frames", "preprocess", "sfm"):
        seconds, mib = measure(stage, _run, out=out, conf=conf, threads=args.threads)
        rows.append({"stage": stage, "seconds": seconds, "peak_mib": mib})
        print(f"{stage}: {seconds:.1f} s, {mib:.0f} MiB", flush=True)
    report = read_json(out / "frames.json")
    registered = len(read_json(out / "sfm.json")["frames"])
    summary = {
        "frames": args.frames,
        "size": [args.width, args.height],
        "max_frames": conf["frames"]["max_frames"],
        "n_kept": report["n_kept"],
        "n_blurred": report["n_blurred"],
        "n_thinned": report["n_thinned"],
        "n_registered": registered,
        "threads": args.threads,
        "rows": rows,
    }
    print(
        f"{args.frames} frames -> {report['n_kept']} kept ({report['n_blurred']} blurred, "
        f"{report['n_thinned']} thinned) -> {registered} registered; peak "
        f"{max(r['peak_mib'] for r in rows):.0f} MiB"
    )
    if args.json:
        write_json(args.json, summary)


if __name__ == "__main__":
    main()
