"""Tiny randomly initialised models with their real processors, for tests, benchmarks and the GPU check.

They exercise the exact transformers code path of each backend (processor, model, post-processing) in well
under a second on a CPU, without any download; their outputs are meaningless by construction.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

TINY_KINDS = ("sam3", "sam3_tracker", "sam", "groundingdino")


def _clip_tokenizer() -> Any:
    from tokenizers import pre_tokenizers
    from transformers import CLIPTokenizer

    alphabet = sorted(pre_tokenizers.ByteLevel.alphabet())
    tokens = ["<|startoftext|>", "<|endoftext|>", *alphabet, *(c + "</w>" for c in alphabet)]
    return CLIPTokenizer(vocab={t: i for i, t in enumerate(tokens)}, merges=[], model_max_length=32)


def _bert_tokenizer() -> Any:
    from transformers import BertTokenizer

    chars = list("abcdefghijklmnopqrstuvwxyz0123456789.,")
    words = ["chair", "table", "red", "box", "sofa", "bed", "lamp", "a", "the"]
    tokens = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", *chars, *("##" + c for c in chars), *words]
    return BertTokenizer(vocab={t: i for i, t in enumerate(dict.fromkeys(tokens))})


def _sam3_vision_config(scale_factors: list[float]) -> Any:
    from transformers import Sam3VisionConfig, Sam3ViTConfig

    vit = Sam3ViTConfig(hidden_size=32, num_hidden_layers=2, num_attention_heads=4, intermediate_size=64,
                        image_size=224, patch_size=14, window_size=8, global_attn_indexes=[0, 1])
    return Sam3VisionConfig(backbone_config=vit, fpn_hidden_size=32, scale_factors=scale_factors)


def save_tiny_sam3(out: Path) -> Path:
    """Sam3Model + Sam3Processor (text prompts), 224 px input, 5 queries."""
    from transformers import (
        Sam3Config,
        Sam3DETRDecoderConfig,
        Sam3DETREncoderConfig,
        Sam3GeometryEncoderConfig,
        Sam3ImageProcessor,
        Sam3MaskDecoderConfig,
        Sam3Model,
        Sam3Processor,
    )

    tok = _clip_tokenizer()
    text = {"hidden_size": 32, "intermediate_size": 64, "projection_dim": 32, "num_hidden_layers": 2,
            "num_attention_heads": 4, "max_position_embeddings": 32, "vocab_size": len(tok),
            "bos_token_id": 0, "eos_token_id": 1, "pad_token_id": 1}
    small = {"hidden_size": 32, "num_layers": 1, "num_attention_heads": 4, "intermediate_size": 64}
    config = Sam3Config(
        vision_config=_sam3_vision_config([2.0, 1.0]), text_config=text,
        geometry_encoder_config=Sam3GeometryEncoderConfig(**small),
        detr_encoder_config=Sam3DETREncoderConfig(**small),
        detr_decoder_config=Sam3DETRDecoderConfig(**small, num_queries=5),
        mask_decoder_config=Sam3MaskDecoderConfig(hidden_size=32, num_upsampling_stages=2, num_attention_heads=4),
    )
    Sam3Model(config).save_pretrained(out)
    Sam3Processor(Sam3ImageProcessor(size={"height": 224, "width": 224}), tok).save_pretrained(out)
    return out


def save_tiny_sam3_tracker(out: Path) -> Path:
    """Sam3TrackerModel + Sam3TrackerProcessor (point and box prompts), 224 px input."""
    from transformers import (
        Sam3ImageProcessor,
        Sam3TrackerConfig,
        Sam3TrackerMaskDecoderConfig,
        Sam3TrackerModel,
        Sam3TrackerProcessor,
        Sam3TrackerPromptEncoderConfig,
    )

    vision = _sam3_vision_config([4.0, 2.0, 1.0])
    vision.backbone_feature_sizes = [[64, 64], [32, 32], [16, 16]]
    config = Sam3TrackerConfig(
        vision_config=vision,
        prompt_encoder_config=Sam3TrackerPromptEncoderConfig(hidden_size=32, image_size=224, patch_size=14),
        mask_decoder_config=Sam3TrackerMaskDecoderConfig(hidden_size=32, mlp_dim=64, num_attention_heads=2,
                                                         iou_head_hidden_dim=32),
    )
    Sam3TrackerModel(config).save_pretrained(out)
    Sam3TrackerProcessor(Sam3ImageProcessor(size={"height": 224, "width": 224})).save_pretrained(out)
    return out


def save_tiny_sam(out: Path) -> Path:
    """SamModel (v1) + SamProcessor (point and box prompts), 256 px input."""
    from transformers import (
        SamConfig,
        SamImageProcessor,
        SamMaskDecoderConfig,
        SamModel,
        SamProcessor,
        SamPromptEncoderConfig,
        SamVisionConfig,
    )

    config = SamConfig(
        vision_config=SamVisionConfig(hidden_size=32, output_channels=32, num_hidden_layers=2, num_attention_heads=2,
                                      image_size=256, window_size=4, global_attn_indexes=[1], num_pos_feats=16,
                                      mlp_dim=64),
        prompt_encoder_config=SamPromptEncoderConfig(hidden_size=32, image_size=256),
        mask_decoder_config=SamMaskDecoderConfig(hidden_size=32, mlp_dim=64, num_attention_heads=2,
                                                 iou_head_hidden_dim=32),
    )
    SamModel(config).save_pretrained(out)
    processor = SamImageProcessor(size={"longest_edge": 256}, pad_size={"height": 256, "width": 256})
    SamProcessor(processor).save_pretrained(out)
    return out


def save_tiny_groundingdino(out: Path) -> Path:
    """GroundingDinoForObjectDetection + GroundingDinoProcessor, 20 queries."""
    from transformers import (
        BertConfig,
        GroundingDinoConfig,
        GroundingDinoForObjectDetection,
        GroundingDinoImageProcessor,
        GroundingDinoProcessor,
        SwinConfig,
    )

    tok = _bert_tokenizer()
    config = GroundingDinoConfig(
        backbone_config=SwinConfig(embed_dim=16, depths=[1, 1, 1, 1], num_heads=[1, 1, 2, 2], window_size=7,
                                   image_size=224, out_indices=[2, 3, 4]),
        text_config=BertConfig(hidden_size=32, num_hidden_layers=1, num_attention_heads=2, intermediate_size=37,
                               max_position_embeddings=64, vocab_size=len(tok)),
        d_model=32, encoder_layers=1, decoder_layers=2, encoder_ffn_dim=32, decoder_ffn_dim=32,
        encoder_attention_heads=2, decoder_attention_heads=2, num_queries=20, encoder_n_points=2,
        decoder_n_points=2, max_text_len=32,
    )
    GroundingDinoForObjectDetection(config).save_pretrained(out)
    image_processor = GroundingDinoImageProcessor(size={"shortest_edge": 224, "longest_edge": 320})
    GroundingDinoProcessor(image_processor, tok).save_pretrained(out)
    return out


def save_tiny(kind: str, out: Path) -> Path:
    """Write the tiny model of backend `kind` (one of TINY_KINDS) to `out` and return it."""
    builders = {"sam3": save_tiny_sam3, "sam3_tracker": save_tiny_sam3_tracker, "sam": save_tiny_sam,
                "groundingdino": save_tiny_groundingdino}
    import torch

    torch.manual_seed(0)
    return builders[kind](out)


__all__ = ["TINY_KINDS", "save_tiny"]
