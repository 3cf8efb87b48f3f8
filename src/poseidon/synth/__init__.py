"""Synthetic ROV survey dives with exact ground truth: sample dive, fixtures and yardstick."""

from poseidon.synth.generate import GENERATOR_VERSION, generate_dive, plan_dive
from poseidon.synth.scene import ObjectScene, ObjectSpec, build_scene

__all__ = [
    "GENERATOR_VERSION",
    "ObjectScene",
    "ObjectSpec",
    "build_scene",
    "generate_dive",
    "plan_dive",
]
