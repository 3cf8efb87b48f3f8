"""Segmentation backends, one file each (a new backend is a new file)."""
