"""A stand-in for `vllm serve` with an OpenAI chat endpoint: it validates requests as vLLM does (image count
against --limit-mm-per-prompt, tokens against --max-model-len, images refused by a text-only model, no
`guided_*` fields since v0.12) and answers with the first allowed choice, recording every body."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import httpx

_VALUES = {"string": "chair", "boolean": True, "number": 4.0, "integer": 1, "array": []}


def _instance(schema: dict[str, Any]) -> dict[str, Any]:
    """A value of every property of a flat JSON schema (what guided decoding would force the shape of)."""
    return {name: _VALUES[prop.get("type", "string")] for name, prop in schema["properties"].items()}


@dataclass
class FakeVLLM:
    """`vllm serve Qwen/Qwen3-VL-8B-Instruct --limit-mm-per-prompt '{"image": N, "video": V}' --max-model-len M`;
    a video costs its frames in pairs, as Qwen3-VL merges them."""

    model: str = "Qwen/Qwen3-VL-8B-Instruct"
    image_limit: int = 24
    video_limit: int = 1
    max_model_len: int = 262_144
    multimodal: bool = True
    tokens_per_image: int = 1200
    tokens_per_video_frame: int = 384
    bodies: list[dict[str, Any]] = field(default_factory=list)

    def __call__(self, request: httpx.Request) -> httpx.Response:
        if request.method == "GET" and request.url.path.endswith("/models"):
            return httpx.Response(200, json={"object": "list", "data": [{"id": self.model, "object": "model"}]})
        body = json.loads(request.content)
        self.bodies.append(body)
        assert not any(k.startswith("guided_") for k in body), "guided_* fields were removed in vLLM v0.12.0"
        images = [p for m in body["messages"] if isinstance(m["content"], list) for p in m["content"]
                  if p["type"] == "image_url"]
        videos = [p for m in body["messages"] if isinstance(m["content"], list) for p in m["content"]
                  if p["type"] == "video_url"]
        if (images or videos) and not self.multimodal:
            return self._error("Qwen/Qwen3-8B is not a multimodal model")
        if len(images) > self.image_limit:
            return self._error(f"At most {self.image_limit} image(s) may be provided in one prompt.")
        if len(videos) > self.video_limit:
            return self._error(f"At most {self.video_limit} video(s) may be provided in one prompt.")
        frames = [v["video_url"]["url"].count(",") for v in videos]  # video/jpeg: one base64 frame per comma
        tokens = (len(json.dumps(body["messages"])) // 400 + self.tokens_per_image * len(images)
                  + sum(self.tokens_per_video_frame * (n + n % 2) for n in frames))
        if tokens + body["max_tokens"] > self.max_model_len:
            return self._error(f"This model's maximum context length is {self.max_model_len} tokens. However, you "
                               f"requested {tokens + body['max_tokens']} tokens in the messages.")
        structured = body.get("structured_outputs") or {}
        text = structured["choice"][0] if "choice" in structured else json.dumps(_instance(structured["json"]))
        return httpx.Response(200, json={"choices": [{"message": {"content": text}}],
                                         "usage": {"prompt_tokens": tokens, "completion_tokens": 1}})

    @staticmethod
    def _error(message: str) -> httpx.Response:
        return httpx.Response(400, json={"object": "error", "message": message, "type": "BadRequestError",
                                         "code": 400})
