"""Whether this machine has a CUDA GPU, asked of the NVIDIA driver itself.

A CUDA build of pycolmap (``pycolmap-cuda12``) or torch says only that it was compiled for
CUDA; on a machine without a GPU (a login node, a CPU laptop that installed the GPU
environment) it still reports ``has_cuda``. The driver's ``cuDeviceGetCount`` tells whether a
device is there, without importing torch. ``CUDA_VISIBLE_DEVICES`` (set by SLURM for a job
that asked for no GPU) is honoured by the driver.
"""

from __future__ import annotations

import ctypes
import functools

DRIVER_LIBRARIES = ("libcuda.so.1", "libcuda.so", "nvcuda.dll")


@functools.cache
def cuda_device_count() -> int:
    """CUDA devices the driver reports, 0 where there is no driver or it fails to start."""
    for name in DRIVER_LIBRARIES:
        try:
            driver = ctypes.CDLL(name)
        except OSError:
            continue
        count = ctypes.c_int(0)
        if driver.cuInit(0) != 0 or driver.cuDeviceGetCount(ctypes.byref(count)) != 0:
            return 0
        return int(count.value)
    return 0


def cuda_unavailable(build_has_cuda: bool, what: str) -> str | None:
    """Why ``what`` (a CUDA build, ``build_has_cuda``) cannot use a GPU here, or None."""
    if not build_has_cuda:
        return f"{what} was built without CUDA"
    if cuda_device_count() == 0:
        return f"{what} has CUDA but this machine has no CUDA device (no driver or none visible)"
    return None
