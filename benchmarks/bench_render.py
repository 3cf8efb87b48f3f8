"""Renderer throughput: frames/s at 640x480 and 1280x720 for a CAD-sized mesh on a textured
seafloor, per rendering mode (software OpenGL through EGL, context and meshes reused).

    .venv/bin/python benchmarks/bench_render.py [--frames 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from poseidon.geometry.render import Light, Renderer
from poseidon.geometry.transforms import invert, make_T
from poseidon.inputs.cad import load_registry
from poseidon.synth.seafloor import make_seafloor
from poseidon.synth.trajectory import look_at

MODES = {
    "lit (spot light)": dict(lights=[Light(kind="spot", intensity=30.0)], ambient=0.02),
    "lit + shadows": dict(lights=[Light(kind="spot", intensity=30.0)], shadows=True),
    "flat + masks": dict(flat=True),
    "flat + masks + normals": dict(flat=True, normals=True),
    "depth + masks (no colour)": dict(color=False),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    args = parser.parse_args()
    cad = load_registry()["barrel"].load_mesh()
    T_obj2floor = make_T(np.eye(3), [0.0, 0.0, 0.53 - 0.2])
    posed = cad.vertices + T_obj2floor[:3, 3]
    floor = make_seafloor(np.random.default_rng(0), posed, cad.faces, "pile", np.full(3, 0.55))
    print(
        f"CAD mesh: {len(cad.faces)} faces; seafloor: {len(floor.mesh.faces)} faces, "
        "2048x2048 texture"
    )
    azimuths = np.linspace(0.0, np.pi, args.frames)
    for width, height in ((640, 480), (1280, 720)):
        K = np.array([[0.8 * width, 0, width / 2], [0, 0.8 * width, height / 2], [0, 0, 1.0]])
        with Renderer(width, height) as renderer:
            for mode, options in MODES.items():
                poses = []
                for a in azimuths:
                    eye = 3.0 * np.array([np.cos(a) * 0.8, np.sin(a) * 0.8, 0.6])
                    T_floor2cam = invert(look_at(eye, np.array([0.0, 0.0, 0.2])))
                    poses.append([T_floor2cam, T_floor2cam @ T_obj2floor])
                renderer.render([floor.render_mesh, cad], poses[0], K, **options)  # warm up
                start = time.perf_counter()
                for p in poses:
                    renderer.render([floor.render_mesh, cad], p, K, **options)
                fps = len(poses) / (time.perf_counter() - start)
                print(f"{width}x{height}  {mode:26s} {fps:6.1f} frames/s")


if __name__ == "__main__":
    main()
