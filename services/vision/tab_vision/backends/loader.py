"""The one way models are loaded: a local directory or a hub id, on the chosen device and dtype."""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path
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


def weights_fingerprint(source: str) -> str:
    """Digest of the names and bytes of the model folder's files: the weights' revision wherever they live.

    Content, not path, so replicas holding the same weights at different paths (or a local copy of a hub
    snapshot) share cache entries. A hub id resolves to its downloaded snapshot folder, which loading has just
    filled, so no network is needed. Hashing reads the files once at start-up (about a second per GB).
    """
    folder = Path(source)
    if not folder.is_dir():
        from transformers.utils import cached_file

        config = cached_file(source, "config.json", local_files_only=True)
        if config is None:
            raise FileNotFoundError(f"no cached snapshot of {source}")
        folder = Path(config).parent
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")):
        with path.open("rb") as fh:
            digest.update(path.name.encode() + b"\0" + hashlib.file_digest(fh, "sha256").digest())
    return digest.hexdigest()[:16]


__all__ = ["Placement", "load_pretrained", "resolve_placement", "weights_fingerprint"]
