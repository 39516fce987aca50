"""Latency models with shared capacity, so that a benchmark's concurrency costs what it costs on one GPU.

SIMULATOR code (not a model): the simulated VLM and the oracle segmenter answer at CPU speed; for `make bench`
they wait as long as the models they stand for would on one NVIDIA H100, and calls in flight share that GPU.

VLM (the paper's Qwen3-VL-32B, Implementation Details), served by vLLM with continuous batching:
  time = prefill + decode + overhead, where
  * prefill: the call's prompt tokens (text + `tokens_per_image` per image) at `PREFILL_TOKENS_PER_S`, a rate
    the calls in prefill *share* equally (processor sharing): eight concurrent calls take as long, together,
    as eight sequential ones; batching saves only the per-call overhead and overlaps decoding.
  * decode: the reply's tokens at `DECODE_S_PER_TOKEN` each; decoding is memory-bound, so at the small batches
    of one job the per-sequence step time hardly grows with the batch, and concurrent calls decode in parallel.
  * overhead: scheduling, detokenisation and HTTP per call.
  * prefix cache: vLLM's automatic prefix caching (on by default since its V1 engine) keeps the KV blocks of
    earlier prompts and skips the prefill of a request's longest cached prefix, images included (their blocks
    are keyed by the image's content hash). `PrefixCache` keeps it at the granularity of the request's content
    parts (a text part or an image, chained by hash, so a part hits only after the same parts before it), full
    16-token blocks only, least recently used out first, blocks available once the request that computed them
    finished its prefill (two concurrent requests with one new prefix both compute it).
Vision (SAM3, 848M parameters): one batch at a time per replica (later requests queue), a batch of n frames
  costing `VISION_BATCH_S + VISION_FRAME_S * n`, where a frame whose ViT trunk output the replica still holds
  (tab_vision.embeddings) costs `VISION_HEAD_FRAME_S` instead of `VISION_FRAME_S`.

Where the constants come from (public figures, rounded):
  * PREFILL 6,000 tokens/s: prefill is compute-bound at ~2 x 32e9 = 64 GFLOP per token; an H100 SXM gives
    ~989 dense BF16 TFLOPS, ~40% of it in practice -> ~6,000 tokens/s. Consistent with GPUStack's vLLM
    performance lab for Qwen3-32B on one H100 (docs.gpustack.ai/2.0/performance-lab/qwen3-32b/h100: 2,100-4,000
    total tokens/s for baseline vLLM under load, decode included).
  * DECODE 25 ms per token: one decode step streams the ~64 GB of BF16 weights through 3.35 TB/s HBM3 (~19 ms),
    plus attention and sampling; the same performance lab reports a mean TPOT of 43-88 ms at high concurrency.
  * OVERHEAD 30 ms per call.
  * PREFIX CACHE 120,000 tokens: Qwen3-VL-32B has 64 layers with 8 KV heads of 128 dims, so a token's K and V
    take 2 x 64 x 8 x 128 x 2 bytes = 256 KiB in BF16; on an 80 GB H100 at vLLM's default 90% memory, FP8
    weights (~34 GB) and activations and the vision encoder (~6 GB) leave ~32 GB, about 120k tokens (the
    `# GPU blocks` vLLM logs at start-up is the real figure of a deployment).
  * VISION 30 ms per frame in a batch, 60 ms per batch: SAM3's paper reports ~30 ms per image (100+ objects) on
    an H200; a hosted SAM3 (docs.prodia.com, inference.sam3.segment.v1) measures ~88 ms per single-image request
    on an H100, i.e. ~60 ms of per-request cost on top of the per-image compute.
  * VISION HEAD 4 ms per frame whose ViT trunk output is reused: the share of a frame's multiply-adds after the
    trunk, from SAM3's published configuration (facebook/sam3 config.json, as in keras_hub's sam3_pcs;
    `sam3_head_share`): the ViT (32 layers, width 1024, MLP 4736, 72 x 72 patches of a 1008 px image, windows of
    24 x 24 but 4 global layers) is ~2,700 GMAC; the FPN neck (transposed convolutions up to 288 x 288 and a 3 x 3
    convolution per level, ~107 GMAC), the DETR encoder (6 layers, width 256, MLP 2048, over the 72 x 72 level),
    the decoder (6 layers, 200 queries) and the mask head's upsampling (~205 GMAC together) are 10.4%; rounded up
    to 4 of 30 ms (13%). The point prompts' tracker has its own neck and a smaller head: the same 4 ms.
"""

from __future__ import annotations

import asyncio
import hashlib
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

PREFILL_TOKENS_PER_S = 6000.0
DECODE_S_PER_TOKEN = 0.025
CALL_OVERHEAD_S = 0.03
VISION_BATCH_S = 0.06
VISION_FRAME_S = 0.03
VISION_HEAD_FRAME_S = 0.004
PREFIX_CACHE_TOKENS = 120_000
#: vLLM's KV block size: only whole blocks of a prefix are cached and reused.
BLOCK_TOKENS = 16

#: One content part of a prompt as the prefix cache sees it: (content key, tokens). The key is the text itself
#: or an image's content hash, with the role of the message that opens at this part.
PromptPart = tuple[str, int]


@dataclass
class _Job:
    remaining: float
    done: asyncio.Future[None]


@dataclass
class ProcessorSharing:
    """A server of `rate` work units per second split equally among the jobs in service (no queue, no batch
    limit): a job of w units alone takes w / rate seconds, n equal jobs together take n * w / rate."""

    rate: float
    _jobs: list[_Job] = field(default_factory=list)
    _last: float = 0.0
    _timer: asyncio.TimerHandle | None = None

    async def serve(self, work: float) -> None:
        """Wait until `work` units have been served at this job's share of the rate."""
        if work <= 0 or self.rate <= 0:
            return
        loop = asyncio.get_running_loop()
        self._advance(loop.time())
        job = _Job(work, loop.create_future())
        self._jobs.append(job)
        self._schedule(loop)
        try:
            await job.done
        finally:
            if job in self._jobs:  # cancelled while in service: its share goes back to the others
                self._advance(loop.time())
                self._jobs.remove(job)
                self._schedule(loop)

    def _advance(self, now: float) -> None:
        if self._jobs:
            served = (now - self._last) * self.rate / len(self._jobs)
            for job in self._jobs:
                job.remaining -= served
        self._last = now

    def _schedule(self, loop: asyncio.AbstractEventLoop) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._jobs:
            first = min(j.remaining for j in self._jobs)
            self._timer = loop.call_at(self._last + max(0.0, first) * len(self._jobs) / self.rate, self._tick, loop)

    def _tick(self, loop: asyncio.AbstractEventLoop) -> None:
        self._timer = None
        self._advance(loop.time())
        for job in [j for j in self._jobs if j.remaining <= 1e-9]:
            self._jobs.remove(job)
            if not job.done.done():
                job.done.set_result(None)
        self._schedule(loop)

    @property
    def in_service(self) -> int:
        return len(self._jobs)


def _chain(parts: Sequence[PromptPart]) -> list[tuple[str, int]]:
    """Each part's key chained with every part before it: a hit means the whole prefix up to it matched."""
    out, h = [], hashlib.sha256()
    for key, tokens in parts:
        h.update(key.encode("utf-8", "surrogatepass"))
        h.update(b"\x00")
        out.append((h.copy().hexdigest(), tokens))
    return out


@dataclass
class PrefixCache:
    """The KV blocks of earlier prompts, `capacity_tokens` at most, least recently used evicted first."""

    capacity_tokens: int
    _blocks: OrderedDict[str, int] = field(default_factory=OrderedDict)
    _used: int = 0

    def cached_tokens(self, parts: Sequence[PromptPart]) -> int:
        """Tokens of the longest cached prefix of `parts`, in whole blocks, and never the last token (vLLM
        always computes at least one token to produce the first output)."""
        hit = 0
        total = sum(t for _, t in parts)
        for key, tokens in _chain(parts):
            if key not in self._blocks:
                break
            self._blocks.move_to_end(key)
            hit += tokens
        return max(0, min(hit - hit % BLOCK_TOKENS, total - 1))

    def insert(self, parts: Sequence[PromptPart]) -> None:
        """Keep `parts`' blocks (after their prefill), evicting the least recently used beyond capacity."""
        if self.capacity_tokens <= 0:
            return
        for key, tokens in _chain(parts):
            if key in self._blocks:
                self._blocks.move_to_end(key)
                continue
            self._blocks[key] = tokens
            self._used += tokens
        while self._used > self.capacity_tokens and self._blocks:
            _, tokens = self._blocks.popitem(last=False)
            self._used -= tokens

    @property
    def used_tokens(self) -> int:
        return self._used

    def clear(self) -> int:
        """Drop every block; returns the tokens they held."""
        dropped, self._used = self._used, 0
        self._blocks.clear()
        return dropped


@dataclass
class VLMLatency:
    """The simulated VLM's token-dependent wait per call: shared prefill, then per-sequence decode (the fixed
    per-call overhead is the simulator's `call_latency_ms`). A zero rate turns prefill off."""

    prefill_tokens_per_s: float = PREFILL_TOKENS_PER_S
    decode_s_per_token: float = DECODE_S_PER_TOKEN
    prefix_cache_tokens: int = 0
    _prefill: ProcessorSharing = field(init=False)
    _cache: PrefixCache = field(init=False)

    def __post_init__(self) -> None:
        self._prefill = ProcessorSharing(self.prefill_tokens_per_s)
        self._cache = PrefixCache(self.prefix_cache_tokens)

    def cached_tokens(self, parts: Sequence[PromptPart]) -> int:
        """What the prefix cache holds of this prompt now (0 with the cache off)."""
        return self._cache.cached_tokens(parts) if self.prefix_cache_tokens > 0 else 0

    async def prefill(self, prompt_tokens: int, cached_tokens: int, parts: Sequence[PromptPart]) -> None:
        """The prompt's uncached tokens at this call's share of the prefill rate; then its blocks are cached."""
        await self._prefill.serve(float(max(0, prompt_tokens - cached_tokens)))
        self._cache.insert(parts)

    def reset_cache(self) -> int:
        return self._cache.clear()

    async def decode(self, completion_tokens: int) -> None:
        if self.decode_s_per_token > 0:
            await asyncio.sleep(self.decode_s_per_token * completion_tokens)

    async def wait(self, prompt_tokens: int, completion_tokens: int) -> None:
        """Prefill with nothing cached, then decode."""
        await self.prefill(prompt_tokens, 0, ())
        await self.decode(completion_tokens)

    def seconds_alone(self, prompt_tokens: int, completion_tokens: int) -> float:
        """What one call waits with nothing else in flight."""
        prefill = prompt_tokens / self.prefill_tokens_per_s if self.prefill_tokens_per_s > 0 else 0.0
        return prefill + self.decode_s_per_token * completion_tokens


def sam3_head_share() -> float:
    """Share of one frame's SAM3 multiply-adds after the ViT trunk (what a reused trunk output does not save), from
    the published configuration (module docstring). Attention counts QK^T and AV; a 2 x 2 transposed convolution
    of stride 2 costs 4 x in x out per input position."""
    patches, width, mlp = 72 * 72, 1024, 4736
    vit = sum(patches * (4 * width**2 + 2 * width * mlp) + patches * 2 * width * (patches if layer in (7, 15, 23, 31)
              else 24 * 24) for layer in range(32))
    d, ffn, queries, text_tokens = 256, 2048, 201, 32
    up = patches * 4 * width * (width // 2)  # 72^2 -> 144^2, 1024 -> 512 channels
    neck = (up + 144**2 * 4 * (width // 2) * d + 288**2 * (d * d + 9 * d * d)  # level 4x
            + up + 144**2 * ((width // 2) * d + 9 * d * d)  # level 2x
            + patches * (width * d + 9 * d * d)  # level 1x
            + 36**2 * (width * d + 9 * d * d))  # level 0.5x
    encoder = 6 * (patches * (8 * d**2 + 2 * d * ffn) + patches * 2 * d * (patches + text_tokens))
    decoder = 6 * (queries * (8 * d**2 + 2 * d * ffn) + queries * 2 * d * (patches + queries))
    mask_head = (72**2 + 144**2 + 288**2) * 9 * d**2 + 200 * 288**2 * d
    after_trunk = neck + encoder + decoder + mask_head
    return after_trunk / (vit + after_trunk)


def bench_env() -> dict[str, str]:
    """The environment that turns both simulators' latency models on with the constants above."""
    return {
        "TAB_SIMVLM_PREFILL_TOKENS_PER_S": str(PREFILL_TOKENS_PER_S),
        "TAB_SIMVLM_DECODE_MS_PER_TOKEN": str(DECODE_S_PER_TOKEN * 1000),
        "TAB_SIMVLM_CALL_LATENCY_MS": str(CALL_OVERHEAD_S * 1000),
        "TAB_SIMVLM_PREFIX_CACHE_TOKENS": str(PREFIX_CACHE_TOKENS),
        "TAB_VISION_ORACLE_BATCH_COST_S": str(VISION_BATCH_S),
        "TAB_VISION_ORACLE_FRAME_COST_S": str(VISION_FRAME_S),
        "TAB_VISION_ORACLE_HEAD_FRAME_COST_S": str(VISION_HEAD_FRAME_S),
    }


__all__ = [
    "BLOCK_TOKENS",
    "CALL_OVERHEAD_S",
    "DECODE_S_PER_TOKEN",
    "PREFILL_TOKENS_PER_S",
    "PREFIX_CACHE_TOKENS",
    "VISION_BATCH_S",
    "VISION_FRAME_S",
    "VISION_HEAD_FRAME_S",
    "PrefixCache",
    "ProcessorSharing",
    "PromptPart",
    "VLMLatency",
    "bench_env",
    "sam3_head_share",
]
