"""Multiview aggregation and burial (paper 3.9-3.10): scale, ICP, rotation averaging, the
seafloor plane, burial depth and how far to trust it."""
