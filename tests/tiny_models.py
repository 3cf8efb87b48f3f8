"""Tiny random-weight foundation models (Grounding DINO, SAM, DINOv2), saved like fetched ones.

Accuracy means nothing with them; they run the real transformers loading and inference code in
seconds on a CPU, for the unit tests and the workflow test of the foundation-model backends.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from poseidon.inputs.models import save_random_dinov2

VOCAB = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "seabed", "underwater", "junk"]


def build_tiny_models(folder: Path, names: Mapping[str, str] | None = None) -> dict[str, Path]:
    """Grounding DINO and SAM with random weights and small configs, saved like hub models in
    ``folder/<name>`` (``names``: kind -> name, e.g. a hub id; default ``dino`` and ``sam``)."""
    import torch
    from transformers import (
        BertConfig,
        BertTokenizer,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessorPil,
        GroundingDinoProcessor,
        SamConfig,
        SamImageProcessorPil,
        SamModel,
        SamProcessor,
        SwinConfig,
    )
    from transformers.models.sam.configuration_sam import (
        SamMaskDecoderConfig,
        SamPromptEncoderConfig,
        SamVisionConfig,
    )

    torch.manual_seed(0)
    folder.mkdir(parents=True, exist_ok=True)
    vocab = folder / "vocab.txt"
    vocab.write_text("\n".join(VOCAB) + "\n")
    swin = SwinConfig(
        embed_dim=16,
        depths=[1, 1, 1, 1],
        num_heads=[1, 1, 1, 1],
        window_size=4,
        image_size=64,
        out_features=["stage2", "stage3", "stage4"],
    )
    bert = BertConfig(
        vocab_size=len(VOCAB),
        hidden_size=16,
        num_hidden_layers=1,
        num_attention_heads=2,
        intermediate_size=32,
        max_position_embeddings=64,
    )
    dino = GroundingDinoConfig(
        backbone_config=swin,
        text_config=bert,
        d_model=32,
        encoder_layers=1,
        decoder_layers=2,
        encoder_ffn_dim=32,
        decoder_ffn_dim=32,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        num_queries=20,
        encoder_n_points=2,
        decoder_n_points=2,
        max_text_len=16,
    )
    names = {"grounding_dino": "dino", "sam": "sam", **(names or {})}
    out = {kind: folder / name for kind, name in names.items()}
    GroundingDinoForObjectDetection(dino).save_pretrained(out["grounding_dino"])
    GroundingDinoProcessor(
        image_processor=GroundingDinoImageProcessorPil(
            size={"shortest_edge": 64, "longest_edge": 96}
        ),
        tokenizer=BertTokenizer(str(vocab)),
    ).save_pretrained(out["grounding_dino"])
    sam = SamConfig(
        vision_config=SamVisionConfig(
            hidden_size=16,
            num_hidden_layers=1,
            num_attention_heads=2,
            mlp_dim=32,
            image_size=64,
            patch_size=8,
            output_channels=16,
            window_size=4,
            global_attn_indexes=[0],
            num_pos_feats=8,
        ),
        prompt_encoder_config=SamPromptEncoderConfig(
            hidden_size=16, image_size=64, patch_size=8, mask_input_channels=4
        ),
        mask_decoder_config=SamMaskDecoderConfig(
            hidden_size=16,
            num_hidden_layers=1,
            num_attention_heads=2,
            mlp_dim=32,
            iou_head_hidden_dim=16,
        ),
    )
    SamModel(sam).save_pretrained(out["sam"])
    SamProcessor(
        image_processor=SamImageProcessorPil(
            size={"longest_edge": 64},
            pad_size={"height": 64, "width": 64},
            mask_size={"longest_edge": 16},
            mask_pad_size={"height": 16, "width": 16},
        )
    ).save_pretrained(out["sam"])
    return out


def build_tiny_dinov2(folder: Path, layers: int = 3) -> Path:
    """DINOv2 with registers, random weights, ``layers`` blocks of width 32, in ``folder``."""
    return save_random_dinov2(
        folder,
        hidden_size=32,
        num_hidden_layers=layers,
        num_attention_heads=2,
        mlp_ratio=2,
        patch_size=14,
        image_size=56,
        num_register_tokens=4,
    )


def build_models_dir(models_dir: Path, ids: Mapping[str, str]) -> dict[str, Path]:
    """Every kind of ``ids`` (kind -> model id) built into ``<models_dir>/<id>``, as
    ``poseidon fetch-models`` lays them out; DINOv2 with 10 blocks, so the default layer 9 is
    there. Returns kind -> folder."""
    out = {}
    if {"grounding_dino", "sam"} <= set(ids):
        out = build_tiny_models(models_dir, {k: ids[k] for k in ("grounding_dino", "sam")})
    if "dinov2" in ids:
        out["dinov2"] = build_tiny_dinov2(models_dir / ids["dinov2"], layers=10)
    return out
