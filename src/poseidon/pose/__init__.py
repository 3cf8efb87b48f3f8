"""Monocular coarse pose (paper 3.8): FoundPose templates, patch features, retrieval and PnP."""
