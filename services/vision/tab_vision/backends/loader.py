"""The one way models are loaded: a local directory or a hub id, on the chosen device and dtype."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import torch

log = logging.getLogger(__name__)

_DTYPES = {"bfloat16": torch.bfloat16, "float16": torch.float16, "float32": torch.float32}


@dataclass(frozen=True)
class Placement:
    """Where and in which precision a model runs."""

    device: torch.device
    dtype: torch.dtype

    @property
    def device_name(self) -> str:
        return str(self.device)

    @property
    def dtype_name(self) -> str:
        return str(self.dtype).removeprefix("torch.")


def resolve_placement(device: str = "auto", dtype: str = "auto") -> Placement:
    """'auto' picks cuda when available; 'auto' dtype is bf16 on GPU (half the memory of fp32), fp32 on CPU."""
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    dev = torch.device(device)
    if dtype == "auto":
        return Placement(dev, torch.bfloat16 if dev.type == "cuda" else torch.float32)
    return Placement(dev, _DTYPES[dtype])


def load_pretrained(
    model_cls: Any, source: str, placement: Placement, *, local_files_only: bool = False
) -> tuple[Any, Any]:
    """(model in eval mode on the placement, its AutoProcessor) from `source` (directory or hub id)."""
    from transformers import AutoProcessor

    log.info("loading %s from %s on %s/%s", model_cls.__name__, source, placement.device_name, placement.dtype_name)
    model = model_cls.from_pretrained(source, dtype=placement.dtype, local_files_only=local_files_only)
    model = model.to(placement.device).eval()
    processor = AutoProcessor.from_pretrained(source, local_files_only=local_files_only)
    return model, processor


__all__ = ["Placement", "load_pretrained", "resolve_placement"]
