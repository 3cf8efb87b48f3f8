"""Synthetic dive generation time: one 40-frame 1280x720 object, with per-part timings.

.venv/bin/python benchmarks/bench_synth.py [--frames 40 --width 1280 --height 720]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from poseidon.geometry.render import Renderer
from poseidon.inputs.cad import load_registry
from poseidon.synth import build_scene, generate_dive, plan_dive
from poseidon.synth.appearance import weather
from poseidon.synth.clip import ClipWriter
from poseidon.synth.hud import Hud
from poseidon.synth.seafloor import grid_axis, heightfield, sediment_texture


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=720)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model", default="barrel")
    args = parser.parse_args()
    registry = load_registry()
    size = dict(n_frames=args.frames, width=args.width, height=args.height)

    with tempfile.TemporaryDirectory() as tmp:
        start, cpu = time.perf_counter(), time.process_time()
        generate_dive(Path(tmp) / "dive", args.seed, n_objects=1, models=[args.model], **size)
        total, cpu = time.perf_counter() - start, time.process_time() - cpu
    # CPU time counts the software rasteriser's threads too; on a shared machine it is the
    # figure that does not depend on what else runs.
    print(
        f"generate_dive: 1 object, {args.frames} frames {args.width}x{args.height}: "
        f"{total:.1f} s wall, {cpu:.1f} s CPU ({total / args.frames:.2f} s/frame), "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )

    spec = plan_dive(args.seed, 1, models=[args.model], **size)[0]
    cad = registry[spec.model]
    start = time.perf_counter()
    scene = build_scene(spec, cad)
    print(f"  scene build             {time.perf_counter() - start:6.2f} s, of which:")
    rng = np.random.default_rng(0)
    posed = scene.clean.vertices @ scene.T_obj2floor[:3, :3].T + scene.T_obj2floor[:3, 3]
    parts = {
        "seafloor texture": lambda: sediment_texture(rng, scene.floor.sediment_rgb),
        "heightfield": lambda: heightfield(
            rng, grid_axis(), grid_axis(), posed, scene.clean.faces, "pile"
        ),
        "encrusted coat": lambda: weather(
            scene.clean,
            scene.T_obj2floor[:3, :3],
            rng,
            0.02,
            scene.floor.sediment_rgb,
            spec.model,
        ),
    }
    for name, part in parts.items():
        start = time.perf_counter()
        part()
        print(f"    {name:21s} {time.perf_counter() - start:6.2f} s")
    with tempfile.TemporaryDirectory() as tmp, Renderer(args.width, args.height) as renderer:
        writer = ClipWriter(renderer, Hud(args.width, args.height))
        start = time.perf_counter()
        writer.write(scene, Path(tmp) / spec.object_id)
        clip = time.perf_counter() - start
    print(f"  clip ({args.frames} frames)       {clip:6.2f} s, per frame:")
    for step, seconds in writer.timings.items():
        print(f"    {step:21s} {1000 * seconds / args.frames:6.0f} ms")


if __name__ == "__main__":
    main()
