"""The ``dinov2`` backend: DINOv2 patch tokens through transformers, as FoundPose uses them.

FoundPose's default is ViT-S/14 with registers and the tokens after block 9 (0-based), put
through the model's final LayerNorm: an intermediate layer keeps more of the patch's position
and local geometry than the last one, which is what 2D-3D matching needs. Blocks after it are
dropped when the model is loaded, so they cost nothing.
"""

from __future__ import annotations

import numpy as np

from poseidon.pose.features.base import PATCH_SIZE, FeatureExtractor

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DEFAULT_MODEL = "facebook/dinov2-with-registers-small"


class Dinov2(FeatureExtractor):
    """DINOv2 tokens of one layer, one per 14x14 patch, on CPU or GPU.

    Weights load through ``poseidon.inputs.models`` (never downloaded); when they are missing
    the run stops with its message naming the model and ``poseidon fetch-models``. Pixels are
    normalised with the model's own processor statistics (ImageNet's for DINOv2). ``info``
    records the device, the folder the model loaded from and the forward passes run.
    """

    name = "dinov2"
    default_conf = {
        # Hugging Face model id or a local folder with config.json and the weights (a
        # `models:` mapping, so that `poseidon fetch-models` finds it).
        "models": {"dinov2": DEFAULT_MODEL},
        # Where `poseidon fetch-models` put the weights (then the Hugging Face cache is tried).
        "models_dir": "models",
        # Transformer block whose output tokens are the descriptors (0-based).
        "layer": 9,
        # auto (GPU when there is one), cpu, cuda or cuda:<n>.
        "device": "auto",
        # Crops per forward pass.
        "batch_size": 8,
    }
    key_exclude = ("models_dir", "device", "batch_size")

    def __init__(self, conf=None):
        super().__init__(conf)
        self._model = None

    def _load(self):
        import torch

        from poseidon.inputs.models import load_pretrained, resolve_device

        device = resolve_device(self.conf["device"])
        name = self.model_name
        model, processor = load_pretrained("dinov2", name, self.conf["models_dir"], device)
        n_layers = model.config.num_hidden_layers
        layer = int(self.conf["layer"])
        if not 0 <= layer < n_layers:
            raise ValueError(
                f"dinov2: layer {layer} does not exist; {name} has "
                f"{n_layers} blocks (0..{n_layers - 1})"
            )
        if model.config.patch_size != PATCH_SIZE:
            raise ValueError(
                f"dinov2: {name} has {model.config.patch_size} px patches, "
                f"templates and queries use {PATCH_SIZE}"
            )
        model.encoder.layer = model.encoder.layer[: layer + 1]
        self._device = torch.device(device)
        mean = getattr(processor, "image_mean", None) or IMAGENET_MEAN
        std = getattr(processor, "image_std", None) or IMAGENET_STD
        self._mean = torch.tensor(mean, device=self._device).view(1, 3, 1, 1)
        self._std = torch.tensor(std, device=self._device).view(1, 3, 1, 1)
        self._n_skip = 1 + int(getattr(model.config, "num_register_tokens", 0))
        self._model = model
        self.info.update(device=device, model=model.name_or_path, forward_passes=0)
        return model

    def check(self) -> None:
        """MissingModelError (naming the model and the fetch command) if the weights are absent."""
        from poseidon.inputs.models import locate

        locate("dinov2", self.model_name, self.conf["models_dir"])

    @property
    def model_name(self) -> str:
        models = self.conf["models"] or {}
        if set(models) != {"dinov2"}:
            raise ValueError(
                f"dinov2: 'models' must map dinov2 to a model id or folder, got {models}"
            )
        return str(models["dinov2"])

    @property
    def model(self):
        """The transformers model, loaded on first use and cut after the chosen block."""
        return self._model if self._model is not None else self._load()

    @property
    def dim(self) -> int:
        return int(self.model.config.hidden_size)

    def _describe(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        import torch

        model = self.model
        g = images.shape[1] // PATCH_SIZE
        out = []
        bs = max(1, int(self.conf["batch_size"]))
        with torch.inference_mode():
            for i in range(0, len(images), bs):
                x = torch.from_numpy(np.ascontiguousarray(images[i : i + bs])).to(self._device)
                x = (x.permute(0, 3, 1, 2).float() / 255.0 - self._mean) / self._std
                # last_hidden_state is the final LayerNorm of the last kept block's tokens.
                tokens = model(pixel_values=x).last_hidden_state[:, self._n_skip :]
                out.append(tokens.reshape(len(x), g, g, -1).float().cpu().numpy())
                self.info["forward_passes"] += 1
        return np.concatenate(out)
