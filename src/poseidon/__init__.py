"""PoseIDON: 6DoF pose and burial depth of seafloor objects from ROV survey video."""

__version__ = "0.1.0"
