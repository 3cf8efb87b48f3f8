"""Rule scene: the object's 3D result (clouds, posed CAD, plane, cameras) as scene.glb."""

from poseidon.core.snake import run_rule
from poseidon.survey.scene import run

run_rule(run, snakemake)  # noqa: F821
