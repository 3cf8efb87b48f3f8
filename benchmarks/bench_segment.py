"""Time per frame of the segment stage, per backend.

From a workflow run, the segment rule's own benchmark files (Snakemake's ``benchmark:``, wall
seconds of the whole job) divided by the frames in masks.json:

    .venv/bin/python benchmarks/bench_segment.py --results results

Or on a synthetic dive, in-process, for each backend (what the rule runs: backend, hulls,
masks.json and the QA picture; the ground-truth cloud stands in for the dense stage, the true
masks for the dive's own). ``grounded_sam`` runs the models' full-size architectures with
random weights when no fetched weights are given, since the time does not depend on them:

    .venv/bin/python benchmarks/bench_segment.py --synthetic --frames 12 --device cpu
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from poseidon.core.io import read_json
from poseidon.segment.segment import SegmentInputs, segment_frames
from poseidon.segment.sheet import masks_sheet

sys.path.insert(0, str(Path(__file__).parent))
from eval_segment import gt_reconstruction  # noqa: E402

from poseidon.synth import generate_dive, plan_dive  # noqa: E402


def from_results(results: Path) -> list[dict]:
    """Rows (object, backend, frames, seconds, s/frame) from the segment rule's benchmarks."""
    rows = []
    for tsv in sorted(results.glob("*/*/benchmarks/segment.tsv")):
        report = read_json(tsv.parents[1] / "masks.json")
        with open(tsv) as fh:
            seconds = float(next(csv.DictReader(fh, delimiter="\t"))["s"])
        n = max(report["n_frames"], 1)
        obj = f"{tsv.parents[2].name}/{tsv.parents[1].name}"
        rows.append({"object": obj, "backend": report["backend"], "frames": n, "s": seconds})
    return rows


def random_weight_models(folder: Path) -> dict[str, str]:
    """Grounding DINO (Swin-T, BERT-base: grounding-dino-tiny's layout) and SAM ViT-B, random."""
    import torch
    from transformers import (
        BertTokenizer,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessorPil,
        GroundingDinoProcessor,
        SamConfig,
        SamImageProcessorPil,
        SamModel,
        SamProcessor,
    )

    torch.manual_seed(0)
    vocab = folder / "vocab.txt"
    words = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "seabed", "underwater", "junk"]
    vocab.write_text("\n".join(words) + "\n")
    dino = folder / "dino"
    GroundingDinoForObjectDetection(GroundingDinoConfig()).save_pretrained(dino)
    GroundingDinoProcessor(
        GroundingDinoImageProcessorPil(), BertTokenizer(str(vocab))
    ).save_pretrained(dino)
    sam = folder / "sam"
    SamModel(SamConfig()).save_pretrained(sam)
    SamProcessor(SamImageProcessorPil()).save_pretrained(sam)
    return {"grounding_dino": str(dino), "sam": str(sam)}


def time_backend(conf: dict, inputs: SegmentInputs, work: Path) -> float:
    """Wall seconds per frame of one segment run, QA picture included."""
    start = time.perf_counter()
    report = segment_frames(conf, inputs, work / "masks", work / "masks.json")
    masks_sheet(inputs.images, read_json(report), work / "masks", work / "qa.png")
    return (time.perf_counter() - start) / len(inputs.images)


def synthetic(args) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        dive = generate_dive(
            tmp / "dive", args.seed, 1, "normal", args.frames, args.width, args.height
        )
        spec = plan_dive(args.seed, 1, "normal", args.frames, args.width, args.height)[0]
        obj = dive / spec.object_id
        rec = tmp / "rec"
        rec.mkdir()
        cameras, dense = gt_reconstruction(obj, spec, rec, np.random.default_rng(args.seed))
        images = {p.stem: p for p in sorted((obj / "frames").iterdir())}
        masks = {p.stem: p for p in sorted((obj / "gt_masks").iterdir())}
        models = args.models or random_weight_models(tmp)
        block = {"models": models, "device": args.device, "batch_size": args.batch_size}
        runs = {
            "geometric": ({"backend": "geometric"}, {"cameras": cameras, "dense": dense}),
            "provided": ({"backend": "provided"}, {"masks": masks}),
            "grounded_sam": ({"backend": "grounded_sam", "grounded_sam": block}, {}),
        }
        for name in args.backends:
            conf, extra = runs[name]
            work = tmp / name
            seconds = time_backend(conf, SegmentInputs(images, **extra), work)
            rows.append(
                {
                    "object": spec.object_id,
                    "backend": name,
                    "frames": len(images),
                    "s": seconds * len(images),
                }
            )
    return rows


def run(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results"))
    parser.add_argument("--synthetic", action="store_true", help="time a synthetic dive instead")
    parser.add_argument("--backends", nargs="+", default=["geometric", "provided", "grounded_sam"])
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=540)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--batch-size", type=int, default=4)
    parser.add_argument(
        "--models",
        default=None,
        type=lambda s: dict(kv.split("=") for kv in s.split(",")),
        help="fetched weights, e.g. grounding_dino=models/IDEA-Research/grounding-dino-tiny,"
        "sam=models/facebook/sam-vit-base (default: random weights)",
    )
    args = parser.parse_args(argv)
    rows = synthetic(args) if args.synthetic else from_results(args.results)
    if not rows:
        print(f"no segment benchmarks under {args.results}/*/*/benchmarks/", file=sys.stderr)
        return 1
    for r in rows:
        print(
            f"{r['object']:32s} {r['backend']:13s} {r['frames']:4d} frames "
            f"{r['s']:8.2f} s  {r['s'] / r['frames']:7.3f} s/frame"
        )
    return 0


if __name__ == "__main__":
    sys.exit(run())
