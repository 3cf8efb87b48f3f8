"""COLMAP's PatchMatch stereo and fusion through pycolmap (needs a CUDA build of pycolmap and a
CUDA device: ``bash run.sh --gpu`` installs ``pycolmap-cuda12``)."""

from __future__ import annotations

from pathlib import Path

import pycolmap

from poseidon.core.gpu import cuda_unavailable
from poseidon.core.ply import PointCloud, read_ply
from poseidon.reconstruct.mvs.base import DenseBackend


class PatchMatch(DenseBackend):
    """Undistorted workspace, PatchMatch depth and normal maps with the geometric consistency
    term, then COLMAP's stereo fusion (which gives colours and normals)."""

    name = "patchmatch"
    default_conf = {
        "max_image_size": 1280,
        "window_radius": 5,
        "num_iterations": 5,
        "geom_consistency": True,
        "filter_min_ncc": 0.1,
        "fusion_min_num_pixels": 5,
        "fusion_max_reproj_error": 2.0,
        "fusion_max_depth_error": 0.01,
        "fusion_max_normal_error": 10.0,
        "num_threads": -1,
    }

    @classmethod
    def unavailable(cls) -> str | None:
        why = cuda_unavailable(pycolmap.has_cuda, "pycolmap")
        return None if why is None else f"{why} (PatchMatch stereo runs on a GPU only)"

    def reconstruct(self, sfm_dir: Path, image_dir: Path, work_dir: Path) -> PointCloud:
        conf = self.conf
        workspace = Path(work_dir) / "mvs"
        pycolmap.undistort_images(workspace, sfm_dir, image_dir, num_threads=conf["num_threads"])
        pm = pycolmap.PatchMatchOptions()
        pm.max_image_size = conf["max_image_size"]
        pm.window_radius = conf["window_radius"]
        pm.num_iterations = conf["num_iterations"]
        pm.geom_consistency = conf["geom_consistency"]
        pm.filter_min_ncc = conf["filter_min_ncc"]
        pycolmap.patch_match_stereo(workspace, options=pm)
        fusion = pycolmap.StereoFusionOptions()
        fusion.max_image_size = conf["max_image_size"]
        fusion.min_num_pixels = conf["fusion_min_num_pixels"]
        fusion.max_reproj_error = conf["fusion_max_reproj_error"]
        fusion.max_depth_error = conf["fusion_max_depth_error"]
        fusion.max_normal_error = conf["fusion_max_normal_error"]
        fusion.num_threads = conf["num_threads"]
        fused = Path(work_dir) / "fused.ply"
        kind = "geometric" if conf["geom_consistency"] else "photometric"
        pycolmap.stereo_fusion(fused, workspace, input_type=kind, options=fusion, output_type="ply")
        return read_ply(fused)
