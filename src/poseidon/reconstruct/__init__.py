"""Segmented 3D reconstruction (paper 3.7): frames, preprocessing, structure from motion,
undistortion, dense stereo and the object/floor split of the cloud."""
