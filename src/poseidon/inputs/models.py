"""Foundation models (Grounding DINO, SAM, DINOv2) through transformers, never downloaded in a run.

A model is named in the config by a Hugging Face id (``IDEA-Research/grounding-dino-tiny``) or
a local folder. A run looks for it, in order, at that folder, at ``<models_dir>/<id>``, and in
the Hugging Face cache, always with ``local_files_only``: survey machines are often offline,
and a run should never depend on a hub. ``fetch`` (the ``poseidon fetch-models`` command, or
the ``fetch_models`` rule) fills ``models_dir`` on a connected machine; copy it over after.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path

KINDS = {
    "grounding_dino": ("AutoModelForZeroShotObjectDetection", "AutoProcessor"),
    "sam": ("AutoModelForMaskGeneration", "AutoProcessor"),
    "dinov2": ("AutoModel", "AutoImageProcessor"),
}
"""Model kind -> (transformers model class, processor class). SAM 2 loads as ``sam``."""
DEFAULT_MODELS_DIR = "models"
OFFLINE_ALTERNATIVE = {
    "grounding_dino": "segment backend (geometric, provided)",
    "sam": "segment backend (geometric, provided)",
    "dinov2": "pose feature backend (templates.backend: silhouette)",
}
FETCH_COMMAND = "poseidon fetch-models"


class MissingModelError(RuntimeError):
    """A model named in the config is in neither its folder nor the cache."""


def _kind(kind: str) -> tuple[str, str]:
    if kind not in KINDS:
        raise ValueError(f"unknown model kind '{kind}' (known: {', '.join(KINDS)})")
    return KINDS[kind]


def model_folder(model_id: str, models_dir: str | Path = DEFAULT_MODELS_DIR) -> Path:
    """Where ``fetch`` puts ``model_id``: ``<models_dir>/<org>/<name>``."""
    return Path(models_dir) / model_id


def _cached(model_id: str) -> bool:
    from huggingface_hub import try_to_load_from_cache

    try:
        return isinstance(try_to_load_from_cache(model_id, "config.json"), str)
    except ValueError:  # not a valid repo id (e.g. a path that does not exist)
        return False


def missing_message(kind: str, model: str, models_dir: str | Path) -> str:
    """The one message a run stops with when ``model`` is nowhere to be found."""
    return (
        f"{kind} model '{model}' is not available offline: not a folder, not in "
        f"{model_folder(model, models_dir)}, not in the Hugging Face cache. On a machine with "
        f"internet access run `{FETCH_COMMAND} --models-dir {models_dir}` (or `snakemake "
        f"--cores 1 fetch_models`), then copy {models_dir}/ here; or choose an offline "
        f"{OFFLINE_ALTERNATIVE.get(kind, 'backend')} in the config."
    )


def locate(kind: str, model: str, models_dir: str | Path = DEFAULT_MODELS_DIR) -> str:
    """The folder (or cached id) that ``model`` loads from; MissingModelError if none."""
    _kind(kind)
    for folder in (Path(model).expanduser(), model_folder(model, models_dir)):
        if (folder / "config.json").is_file():
            return str(folder)
    if _cached(model):
        return model
    raise MissingModelError(missing_message(kind, model, models_dir))


def resolve_device(device: str = "auto") -> str:
    """``auto`` is the first GPU when torch sees one, else the CPU."""
    if device != "auto":
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def load_pretrained(
    kind: str,
    model_id_or_path: str,
    models_dir: str | Path = DEFAULT_MODELS_DIR,
    device: str = "cpu",
):
    """(model in eval mode on ``device``, its processor) of a ``kind`` in :data:`KINDS`.

    Never downloads; raises MissingModelError naming the model and the fetch command.
    """
    import transformers

    model_cls, proc_cls = (getattr(transformers, name) for name in _kind(kind))
    source = locate(kind, model_id_or_path, models_dir)
    model = model_cls.from_pretrained(source, local_files_only=True)
    processor = proc_cls.from_pretrained(source, local_files_only=True)
    return model.eval().to(resolve_device(device)), processor


def fetch(
    kind: str,
    model_id: str,
    models_dir: str | Path = DEFAULT_MODELS_DIR,
    source: str | None = None,
    force: bool = False,
) -> Path:
    """Download ``model_id`` (or copy it from ``source``, a folder) into ``models_dir``.

    Model and processor are saved with ``save_pretrained``, so the folder loads with the
    installed transformers exactly as a run will load it; the download cache is temporary.
    Returns the folder; an existing one is kept unless ``force``.
    """
    import transformers

    model_cls, proc_cls = (getattr(transformers, name) for name in _kind(kind))
    target = model_folder(model_id, models_dir)
    if (target / "config.json").is_file() and not force:
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".fetch-") as tmp:
        staging = Path(tmp) / "model"
        origin = source or model_id
        model_cls.from_pretrained(origin, cache_dir=Path(tmp) / "cache").save_pretrained(staging)
        proc_cls.from_pretrained(origin, cache_dir=Path(tmp) / "cache").save_pretrained(staging)
        if target.exists():
            shutil.rmtree(target)
        staging.rename(target)
    return target


def configured_models(config: Mapping, models_dir: str | None = None) -> list[tuple[str, str, str]]:
    """(kind, model id, models dir) of every model a workflow config names.

    A model is named under any section's ``models:`` mapping of kind to id (e.g.
    ``segment.grounded_sam.models.sam``); its folder is the nearest enclosing ``models_dir``
    (default ``models``). Local folders are left out: there is nothing to fetch.
    """
    found: list[tuple[str, str, str]] = []

    def walk(node: Mapping, folder: str) -> None:
        folder = str(node.get("models_dir") or folder)
        models = node.get("models")
        if isinstance(models, Mapping):
            for kind, model in models.items():
                if kind in KINDS and model and not Path(str(model)).expanduser().is_dir():
                    entry = (str(kind), str(model), folder)
                    if entry not in found:
                        found.append(entry)
        for value in node.values():
            if isinstance(value, Mapping):
                walk(value, folder)

    walk(config, models_dir or DEFAULT_MODELS_DIR)
    if models_dir is not None:
        found = [(k, m, models_dir) for k, m, _ in found]
    return found


def save_random_dinov2(folder: str | Path, **config) -> Path:
    """A DINOv2-with-registers model of random weights and ``config`` (transformers'
    ``Dinov2WithRegistersConfig`` fields), saved in ``folder`` like a fetched model.

    For timing and testing the real loading and feature code where no weights can be had.
    """
    import torch
    from transformers import (
        BitImageProcessorPil,
        Dinov2WithRegistersConfig,
        Dinov2WithRegistersModel,
    )

    folder = Path(folder)
    torch.manual_seed(0)
    Dinov2WithRegistersModel(Dinov2WithRegistersConfig(**config)).save_pretrained(folder)
    BitImageProcessorPil(
        image_mean=[0.485, 0.456, 0.406], image_std=[0.229, 0.224, 0.225]
    ).save_pretrained(folder)
    return folder
