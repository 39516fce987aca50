"""Qwen2-VL / Qwen2.5-VL / Qwen3-VL in process (transformers), for a single-GPU host without a model server.

Loaded once from `TAB_VLM_MODEL` (a local folder or a hub id) with the model and processor classes of the
checkpoint's `model_type` (`QWEN_VL`), never Auto*, after the folder is vetted (tab_common.checkpoints): a wrong
or incomplete folder fails at start-up with one line. Greedy decoding at temperature 0. Calls are serialised on
one device (a lock): the GPU runs one generation at a time, and the service's semaphore still bounds what waits.
"""

from __future__ import annotations

import asyncio
import io
import time
from pathlib import Path
from typing import Any

from PIL import Image

from tab_common.checkpoints import (
    CheckpointError,
    CheckpointSpec,
    checkpoint_model_type,
    inspect_checkpoint,
    resolve_checkpoint,
)
from tab_vlm.backends.base import BackendUnavailable, ChatCall, ImagePart, Reply, VideoPart
from tab_vlm.config import Settings


def _qwen(model_class: str, processor_class: str, example: str, *, model_type: str) -> CheckpointSpec:
    return CheckpointSpec(model_class=model_class, processor_class=processor_class, model_types=(model_type,),
                          processor_classes=(processor_class,), example=example, tokenizer=True, chat_template=True)


# config.json model_type -> the classes of that family (names as transformers 5 and the hub repositories carry them)
QWEN_VL: dict[str, CheckpointSpec] = {
    "qwen2_vl": _qwen("Qwen2VLForConditionalGeneration", "Qwen2VLProcessor", "Qwen/Qwen2-VL-7B-Instruct",
                      model_type="qwen2_vl"),
    "qwen2_5_vl": _qwen("Qwen2_5_VLForConditionalGeneration", "Qwen2_5_VLProcessor", "Qwen/Qwen2.5-VL-7B-Instruct",
                        model_type="qwen2_5_vl"),
    "qwen3_vl": _qwen("Qwen3VLForConditionalGeneration", "Qwen3VLProcessor", "Qwen/Qwen3-VL-8B-Instruct",
                      model_type="qwen3_vl"),
    "qwen3_vl_moe": _qwen("Qwen3VLMoeForConditionalGeneration", "Qwen3VLProcessor",
                          "Qwen/Qwen3-VL-30B-A3B-Instruct", model_type="qwen3_vl_moe"),
}


def checkpoint_spec(folder: Path) -> CheckpointSpec:
    """The Qwen-VL family of a checkpoint folder, vetted; CheckpointError (one line) for anything else."""
    model_type = checkpoint_model_type(folder)
    spec = QWEN_VL.get(model_type)
    if spec is None:
        raise CheckpointError(f"wrong checkpoint: {folder} holds a '{model_type}' model; the transformers backend "
                              f"loads {', '.join(QWEN_VL)} checkpoints (such as Qwen/Qwen3-VL-8B-Instruct)")
    inspect_checkpoint(folder, spec, "the transformers backend")
    return spec


def _hf_messages(call: ChatCall) -> list[dict[str, Any]]:
    """Our messages in the processor's chat format; images as PIL in their original order. A video's frames go
    in as consecutive images: this in-process backend serves development and checks, where the token saving of
    a video input does not matter, and every image processor takes images."""
    out: list[dict[str, Any]] = []
    for message in call.messages:
        content: list[dict[str, Any]] = []
        for part in message.parts:
            frames = part.frames if isinstance(part, VideoPart) else (part,) if isinstance(part, ImagePart) else ()
            for frame in frames:
                content.append({"type": "image", "image": Image.open(io.BytesIO(frame.jpeg)).convert("RGB")})
            if isinstance(part, str) and part:
                content.append({"type": "text", "text": part})
        out.append({"role": message.role, "content": content})
    return out


class TransformersBackend:
    name = "transformers"

    def __init__(self, model: Any, processor: Any, settings: Settings) -> None:
        self._model = model
        self._processor = processor
        self.device = str(model.device)
        self._settings = settings
        self._lock = asyncio.Lock()

    @classmethod
    def load(cls, settings: Settings) -> TransformersBackend:
        """Load model and processor once; device 'auto' is CUDA when available, dtype 'auto' bf16 on GPU."""
        import torch
        import transformers

        folder = resolve_checkpoint(settings.model)
        spec = checkpoint_spec(folder)
        device = settings.device if settings.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
        if settings.dtype == "auto":
            dtype = torch.bfloat16 if device.startswith("cuda") else torch.float32
        else:
            dtype = getattr(torch, settings.dtype)
        processor = getattr(transformers, spec.processor_class).from_pretrained(folder, local_files_only=True)
        model = getattr(transformers, spec.model_class).from_pretrained(folder, dtype=dtype, local_files_only=True)
        return cls(model.to(device).eval(), processor, settings)

    def _generate(self, call: ChatCall) -> Reply:
        import torch

        start = time.perf_counter()
        inputs = self._processor.apply_chat_template(
            _hf_messages(call), add_generation_prompt=True, tokenize=True, return_dict=True, return_tensors="pt"
        ).to(self._model.device)
        options: dict[str, Any] = {"max_new_tokens": call.max_tokens, "do_sample": call.temperature > 0}
        if call.temperature > 0:
            options["temperature"] = call.temperature
        if call.stop:
            options.update(stop_strings=list(call.stop), tokenizer=self._processor.tokenizer)
        with torch.inference_mode():
            output = self._model.generate(**inputs, **options)
        prompt_len = inputs["input_ids"].shape[1]
        new_tokens = output[0, prompt_len:]
        text = self._processor.decode(new_tokens, skip_special_tokens=True)
        return Reply(text=text, prompt_tokens=int(prompt_len), completion_tokens=int(new_tokens.shape[0]),
                     latency_ms=(time.perf_counter() - start) * 1000.0)

    async def complete(self, call: ChatCall) -> Reply:
        async with self._lock:
            try:
                return await asyncio.to_thread(self._generate, call)
            except (RuntimeError, MemoryError) as exc:
                raise BackendUnavailable(f"in-process model failed: {type(exc).__name__}: {exc}"[:300]) from exc

    async def ready(self) -> tuple[bool, str]:
        dtype = str(self._model.dtype).removeprefix("torch.")
        return True, f"{self._settings.model} on {self._model.device} in {dtype}"

    async def aclose(self) -> None:
        return None


__all__ = ["QWEN_VL", "TransformersBackend", "checkpoint_spec"]
