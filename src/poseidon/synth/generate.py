"""Write a synthetic survey dive in the dive format of DESIGN.md, deterministic by seed.

Per dive: ``dive.yaml`` (unknown intrinsics), ``objects.csv`` and ``overlay.png``; per object
(``clip.py``): ``frames/*.jpg``, ``nav.csv``, ``gt.json`` and ``gt_masks/*.png``.
"""

from __future__ import annotations

import csv
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
import yaml

from poseidon.geometry.render import Renderer
from poseidon.inputs.cad import CadModel, load_registry
from poseidon.synth.clip import DIVE_DATE, FRAME_STEP_S, ClipWriter
from poseidon.synth.hud import Hud
from poseidon.synth.layout import place_objects
from poseidon.synth.lens import LENSES
from poseidon.synth.scene import DIFFICULTIES, ObjectSpec, build_scene, pick

GENERATOR_VERSION = "2"
FRAMES_PER_CLIP = (30, 60)


def plan_dive(
    seed: int,
    n_objects: int = 3,
    difficulty: str = "normal",
    n_frames: int | None = None,
    width: int = 1280,
    height: int = 720,
    models: Sequence[str] | None = None,
    lens: str = "rov",
) -> list[ObjectSpec]:
    """The objects of a dive: model, id, place, clip length, seed and lens of each.

    Models are drawn from the difficulty's mix, or cycle through ``models`` in a drawn order.
    ``lens`` is one of ``poseidon.synth.lens.LENSES``.
    """
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty must be one of {', '.join(DIFFICULTIES)}, got {difficulty!r}")
    if n_objects < 1:
        raise ValueError(f"n_objects must be at least 1, got {n_objects}")
    if n_frames is not None and n_frames < 2:
        raise ValueError(f"n_frames must be at least 2, got {n_frames}")
    if lens not in LENSES:
        raise ValueError(f"lens must be one of {', '.join(LENSES)}, got {lens!r}")
    rng = np.random.default_rng(seed)
    weights = DIFFICULTIES[difficulty].models
    # Given models take turns in a drawn order, so that each appears once there are enough.
    order = [models[i] for i in rng.permutation(len(models))] if models else None
    places = place_objects(rng, n_objects)
    specs = []
    start = 600.0
    for i, where in enumerate(places):
        model = order[i % len(order)] if order else pick(rng, weights)
        frames = n_frames or int(rng.integers(FRAMES_PER_CLIP[0], FRAMES_PER_CLIP[1] + 1))
        specs.append(
            ObjectSpec(
                object_id=f"{model}_{i + 1:02d}",
                model=model,
                seed=int(rng.integers(2**31)),
                difficulty=difficulty,
                n_frames=frames,
                width=width,
                height=height,
                lat=where["lat"],
                lon=where["lon"],
                depth_m=where["depth_m"],
                cluster=where["cluster"],
                start_s=start,
                lens=lens,
            )
        )
        start += frames * FRAME_STEP_S + float(rng.uniform(300.0, 900.0))
    return specs


def _clear(out_dir: Path) -> None:
    """Make ``out_dir`` empty; only an earlier synthetic dive is ever deleted."""
    if not out_dir.exists() or not any(out_dir.iterdir()):
        return
    marker = out_dir / "dive.yaml"
    settings = yaml.safe_load(marker.read_text()) if marker.is_file() else None
    if not isinstance(settings, dict) or "synthetic" not in settings:
        raise FileExistsError(f"{out_dir}: exists and is not a synthetic dive; not overwriting")
    shutil.rmtree(out_dir)


def generate_dive(
    out_dir: Path,
    seed: int,
    n_objects: int = 3,
    difficulty: str = "normal",
    n_frames: int | None = None,
    width: int = 1280,
    height: int = 720,
    models: list[str] | None = None,
    name: str | None = None,
    registry: Mapping[str, CadModel] | None = None,
    lens: str = "rov",
) -> Path:
    """Write a synthetic dive into ``out_dir`` (replacing an earlier synthetic dive there).

    Same arguments, same bytes. ``models`` restricts the CAD models drawn (default: the
    difficulty's mix); ``n_frames`` fixes the clip length (default: 30 to 60 frames drawn per
    object); ``registry`` defaults to the repository's models.yaml; ``lens`` picks the cameras
    (``rov``: wide-angle and distorted as the difficulty draws them; ``wide``: no distortion;
    ``pinhole``: the first generator's cameras). Returns ``out_dir``.
    """
    out_dir = Path(out_dir)
    registry = load_registry() if registry is None else registry
    specs = plan_dive(seed, n_objects, difficulty, n_frames, width, height, models, lens)
    unknown = sorted({s.model for s in specs} - set(registry))
    if unknown:
        raise ValueError(f"unknown CAD model(s) {', '.join(unknown)}; known: {', '.join(registry)}")
    _clear(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # dive.yaml first: it marks a half-written dive as synthetic, so a rerun may replace it.
    settings = {
        "name": name or f"synth-{difficulty}-s{seed}",
        "date": DIVE_DATE.strftime("%Y-%m-%d"),
        "overlay_mask": "overlay.png",
        "crop": None,
        "camera": None,
        "frame_step_s": FRAME_STEP_S,
        "dump_years": [1947, 1961],
        "synthetic": {
            "seed": int(seed),
            "difficulty": difficulty,
            "lens": lens,
            "generator": GENERATOR_VERSION,
        },
    }
    (out_dir / "dive.yaml").write_text(yaml.safe_dump(settings, sort_keys=False))
    hud = Hud(width, height)
    with Renderer(width, height) as renderer:
        clips = ClipWriter(renderer, hud)
        for spec in specs:
            clips.write(build_scene(spec, registry[spec.model]), out_dir / spec.object_id)
    cv2.imwrite(str(out_dir / "overlay.png"), hud.mask)
    with open(out_dir / "objects.csv", "w", newline="") as fh:
        rows = csv.writer(fh, lineterminator="\n")
        rows.writerow(["object_id", "cad_model", "lat", "lon", "depth_m", "notes"])
        for s in specs:
            notes = f"synthetic {difficulty}; {s.cluster} cluster"
            rows.writerow(
                [s.object_id, s.model, f"{s.lat:.7f}", f"{s.lon:.7f}", f"{s.depth_m:.1f}", notes]
            )
    return out_dir
