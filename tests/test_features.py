"""Patch-feature backends: DINOv2 through its real code path on a tiny model, the offline one."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

os.environ["HF_HUB_OFFLINE"] = "1"

from poseidon.inputs.models import MissingModelError  # noqa: E402
from poseidon.pose.features import BACKENDS, load_extractor  # noqa: E402
from poseidon.pose.features.silhouette import ray_lengths  # noqa: E402
from tiny_models import build_tiny_dinov2  # noqa: E402


@pytest.fixture(scope="module")
def tiny_dinov2(tmp_path_factory) -> Path:
    return build_tiny_dinov2(tmp_path_factory.mktemp("tiny_dinov2"))


@pytest.fixture(autouse=True)
def empty_hub_cache(tmp_path, monkeypatch):
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hub"))


def _crops(n: int, side: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (n, side, side, 3), dtype=np.uint8)
    masks = np.zeros((n, side, side), bool)
    masks[:, side // 4 : 3 * side // 4, side // 4 : 3 * side // 4] = True
    return images, masks


def test_dinov2_tokens_of_the_chosen_layer(tiny_dinov2):
    import torch
    from transformers import AutoModel

    conf = {"models": {"dinov2": str(tiny_dinov2)}, "layer": 1, "device": "cpu", "batch_size": 1}
    ext = load_extractor("dinov2", conf)
    images, masks = _crops(2, 70)
    out = ext.describe(images, masks)
    assert out.shape == (2, 5, 5, 32) and out.dtype == np.float32
    assert ext.info == {"device": "cpu", "model": str(tiny_dinov2), "forward_passes": 2}
    assert len(ext.model.encoder.layer) == 2  # blocks after the chosen one are dropped

    # The same tokens by hand: hidden state after block 1, final LayerNorm, no CLS/registers.
    ref = AutoModel.from_pretrained(tiny_dinov2, local_files_only=True).eval()
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    x = (torch.from_numpy(images).permute(0, 3, 1, 2).float() / 255 - mean) / std
    with torch.no_grad():
        hidden = ref(pixel_values=x, output_hidden_states=True).hidden_states[2]
        tokens = ref.layernorm(hidden)[:, 5:].reshape(2, 5, 5, 32).numpy()
    np.testing.assert_allclose(out, tokens, atol=1e-4)


def test_dinov2_refuses_a_missing_layer(tiny_dinov2):
    ext = load_extractor("dinov2", {"models": {"dinov2": str(tiny_dinov2)}, "layer": 3})
    with pytest.raises(ValueError, match="layer 3 does not exist"):
        ext.describe(*_crops(1, 28))


def test_dinov2_without_weights_names_the_model_and_the_fetch_command(tmp_path):
    conf = {
        "models": {"dinov2": "facebook/dinov2-with-registers-small"},
        "models_dir": str(tmp_path / "models"),
    }
    ext = load_extractor("dinov2", conf)
    with pytest.raises(MissingModelError, match="dinov2-with-registers-small") as err:
        ext.describe(*_crops(1, 28))
    assert "poseidon fetch-models" in str(err.value)
    with pytest.raises(MissingModelError):  # what the workflow calls before any job starts
        ext.check()


def test_loader_names_the_backends_and_refuses_unknown_options():
    with pytest.raises(ValueError, match="dinov2, silhouette"):
        load_extractor("sift")
    with pytest.raises(ValueError, match="unknown setting"):
        load_extractor("silhouette", {"n_rayz": 8})
    assert set(BACKENDS) == {"dinov2", "silhouette"}


def test_ray_lengths_of_a_rectangle():
    mask = np.zeros((420, 420), bool)
    mask[100:300, 50:400] = True
    rays = ray_lengths(mask, 16)
    # Patch (14, 14) has its centre at (202.5, 202.5); rays 0, 4, 8, 12 go right, down, left, up.
    np.testing.assert_allclose(rays[14, 14, [0, 4, 8, 12]], [197.5, 97.5, 152.5, 102.5], atol=2.5)
    diag = np.hypot(97.5, 97.5)  # down-right at 45 degrees meets the bottom edge
    assert rays[14, 14, 2] == pytest.approx(diag, abs=3.5)
    assert (rays[0, 0] == 0).all()  # off the mask


def test_silhouette_descriptors_ignore_texture_in_their_shape_part():
    ext = load_extractor("silhouette")
    images, masks = _crops(2, 112)
    images[1] = 255 - images[1]
    out = ext.describe(images, masks)
    assert out.shape == (2, 8, 8, ext.dim) and ext.dim == 16 + 2 + 72
    shape = ext.conf["n_rays"] + 2
    np.testing.assert_array_equal(out[0, ..., :shape], out[1, ..., :shape])
    np.testing.assert_array_equal(out, ext.describe(images, masks))  # deterministic


def test_silhouette_edges_follow_the_image():
    ext = load_extractor("silhouette", {"w_rays": 0.0, "w_position": 0.0})
    side = 112
    mask = np.ones((1, side, side), bool)
    stripes = np.zeros((side, side), np.uint8)
    stripes[:, ::8] = 255
    vertical = cv2.GaussianBlur(stripes, (0, 0), 1.0)
    images = np.stack([np.dstack([vertical] * 3), np.dstack([vertical.T] * 3)])
    out = ext.describe(images, np.repeat(mask, 2, axis=0))
    hist_v = out[0, 4, 4, 18 + 4 * 8 : 18 + 5 * 8]  # the patch's own cell
    hist_h = out[1, 4, 4, 18 + 4 * 8 : 18 + 5 * 8]
    # Vertical stripes: horizontal gradients (bin of angle 0); horizontal stripes: 90 degrees.
    assert hist_v.argmax() in (0, 7) and hist_h.argmax() in (3, 4)
