"""Geometry shared by the stages: rigid and similarity transforms, symmetries, cameras and
projection, plane fits, offscreen rendering."""
