"""Multi-view stereo backends of the dense stage, one file each behind one interface."""
