"""The GPU path's selection logic, on a CPU machine: what each stage picks when pycolmap or
torch is a CUDA build, with and without a device, and the GPU environment run.sh installs."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pycolmap
import pytest

from poseidon.core import gpu
from poseidon.reconstruct import dense, sfm
from poseidon.reconstruct.mvs.cpu import CpuMvs
from poseidon.reconstruct.mvs.patchmatch import PatchMatch

REPO = Path(__file__).resolve().parents[1]


class FakeDriver:
    """libcuda's two calls: cuInit's result code, and the device count it reports."""

    def __init__(self, count: int, init_error: int = 0):
        self.count, self.init_error = count, init_error

    def cuInit(self, flags):  # noqa: N802 (the driver's name)
        return self.init_error

    def cuDeviceGetCount(self, ref):  # noqa: N802
        ref._obj.value = self.count
        return 0


@pytest.fixture
def driver(monkeypatch):
    """Install a fake libcuda (or none: ``driver(None)``) for :func:`gpu.cuda_device_count`."""

    def install(fake):
        def cdll(name):
            if fake is None:
                raise OSError(f"{name}: cannot open shared object file")
            return fake

        gpu.cuda_device_count.cache_clear()
        monkeypatch.setattr(gpu.ctypes, "CDLL", cdll)

    yield install
    gpu.cuda_device_count.cache_clear()


def test_device_count_from_the_driver(driver):
    driver(None)
    assert gpu.cuda_device_count() == 0
    driver(FakeDriver(2))
    assert gpu.cuda_device_count() == 2
    driver(FakeDriver(3, init_error=100))  # CUDA_ERROR_NO_DEVICE
    assert gpu.cuda_device_count() == 0


@pytest.mark.parametrize(
    ("has_cuda", "devices", "backend", "sift"),
    [
        (False, 0, CpuMvs, pycolmap.Device.cpu),
        (False, 1, CpuMvs, pycolmap.Device.cpu),
        (True, 0, CpuMvs, pycolmap.Device.cpu),
        (True, 1, PatchMatch, pycolmap.Device.cuda),
    ],
)
def test_auto_takes_the_gpu_only_where_build_and_device_are_there(
    monkeypatch, driver, has_cuda, devices, backend, sift
):
    monkeypatch.setattr(pycolmap, "has_cuda", has_cuda)
    driver(FakeDriver(devices))
    assert dense.pick_backend("auto") is backend
    assert sfm.sift_device({"device": "auto"}) == sift
    assert sfm.sift_device({"device": "cpu"}) == pycolmap.Device.cpu
    why = PatchMatch.unavailable()
    if backend is PatchMatch:
        assert why is None
    else:
        assert "without CUDA" in why if not has_cuda else "no CUDA device" in why
        with pytest.raises(RuntimeError, match="cannot run here"):
            dense.pick_backend("patchmatch")


def test_sift_device_rejects_unknown_names():
    with pytest.raises(ValueError, match="sfm.device"):
        sfm.sift_device({"device": "gpu0"})


def pins(text: str) -> dict[str, str]:
    return dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)", text, re.M))


def test_gpu_environment_swaps_pycolmap_for_its_cuda_build():
    """``bash run.sh --gpu`` installs environment.txt with pycolmap-cuda12 at pycolmap's
    version in its place (both wheels hold the module ``pycolmap``: never both)."""
    script = (REPO / "run.sh").read_text()
    function = re.search(r"^requirements\(\) \{.*?^\}", script, re.S | re.M).group(0)
    out = {}
    for flag in ("0", "1"):
        out[flag] = subprocess.run(
            ["bash", "-c", f"{function}\nGPU={flag}; requirements"],
            cwd=REPO, capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
    cpu, gpu_env = pins(out["0"]), pins(out["1"])
    assert cpu == pins((REPO / "environment.txt").read_text())
    assert "pycolmap" not in gpu_env
    assert gpu_env["pycolmap-cuda12"] == cpu["pycolmap"]
    assert {k: v for k, v in gpu_env.items() if k != "pycolmap-cuda12"} == {
        k: v for k, v in cpu.items() if k != "pycolmap"
    }
