"""Foundation-model loading: tiny Grounding DINO and SAM built from configs, never downloaded."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

os.environ["HF_HUB_OFFLINE"] = "1"

from conftest import REPO  # noqa: E402
from poseidon import cli
from poseidon.inputs import models  # noqa: E402
from tiny_models import build_tiny_models  # noqa: E402


@pytest.fixture(scope="session")
def tiny_models(tmp_path_factory) -> dict[str, Path]:
    return build_tiny_models(tmp_path_factory.mktemp("tiny_models"))


@pytest.fixture(autouse=True)
def empty_hub_cache(tmp_path, monkeypatch):
    """No test sees a real Hugging Face cache: absent means absent."""
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hub"))


def test_load_from_a_local_folder(tiny_models):
    model, processor = models.load_pretrained("grounding_dino", str(tiny_models["grounding_dino"]))
    assert type(model).__name__ == "GroundingDinoForObjectDetection"
    assert not model.training and type(processor).__name__ == "GroundingDinoProcessor"
    sam, sam_processor = models.load_pretrained("sam", str(tiny_models["sam"]), device="auto")
    assert type(sam).__name__ == "SamModel" and type(sam_processor).__name__ == "SamProcessor"


def test_fetch_into_models_dir_then_load_by_id(tiny_models, tmp_path):
    folder = models.fetch("sam", "tiny-org/sam", tmp_path / "models", source=tiny_models["sam"])
    assert folder == tmp_path / "models" / "tiny-org" / "sam"
    assert (folder / "config.json").is_file() and (folder / "processor_config.json").is_file()
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".fetch-")]
    assert models.locate("sam", "tiny-org/sam", tmp_path / "models") == str(folder)
    model, _ = models.load_pretrained("sam", "tiny-org/sam", tmp_path / "models")
    assert model.config.vision_config.hidden_size == 16


def test_missing_model_names_it_and_the_fetch_command(tmp_path):
    with pytest.raises(models.MissingModelError) as err:
        models.load_pretrained("sam", "facebook/sam-vit-base", tmp_path / "models")
    message = str(err.value)
    assert "'facebook/sam-vit-base'" in message
    assert f"poseidon fetch-models --models-dir {tmp_path / 'models'}" in message
    assert str(tmp_path / "models" / "facebook" / "sam-vit-base") in message


def test_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="unknown model kind 'clip'"):
        models.locate("clip", "openai/clip")


def test_configured_models_of_the_workflow_config():
    config = yaml.safe_load((REPO / "config/config.yaml").read_text())
    found = models.configured_models(config)
    assert found[:2] == [
        ("grounding_dino", "IDEA-Research/grounding-dino-tiny", "models"),
        ("sam", "facebook/sam-vit-base", "models"),
    ]
    assert all(kind in models.KINDS for kind, _, _ in found)
    section = {"grounded_sam": {"models_dir": "/w", "models": {"sam": "org/a"}}}
    section["overrides"] = {"d7": {"grounded_sam": {"models": {"sam": "org/b"}}}}
    assert models.configured_models({"segment": section}) == [
        ("sam", "org/a", "/w"),
        ("sam", "org/b", "models"),
    ]
    assert models.configured_models({"segment": section}, "/m")[1] == ("sam", "org/b", "/m")


def test_fetch_models_command_fetches_what_the_config_names(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(models, "fetch", lambda *args, **kw: calls.append(args) or Path("x"))
    cfg = tmp_path / "survey.yaml"
    cfg.write_text(yaml.safe_dump({"segment": {"grounded_sam": {"models_dir": "m2"}}}))
    argv = ["fetch-models", "--configfile", str(REPO / "config/config.yaml"), str(cfg)]
    assert cli.main([*argv, "--model", "dinov2=facebook/dinov2-small"]) == 0
    assert calls[:2] == [
        ("grounding_dino", "IDEA-Research/grounding-dino-tiny", "m2"),
        ("sam", "facebook/sam-vit-base", "m2"),
    ]
    assert calls[-1] == ("dinov2", "facebook/dinov2-small", "models")
    assert cli.main(["fetch-models", "--configfile", str(cfg), "--model", "bad"]) == 2
