"""The shared-capacity latency model: concurrent calls share the prefill rate instead of each getting it whole."""

from __future__ import annotations

import asyncio

from tab_sim.latency import BLOCK_TOKENS, PREFIX_CACHE_TOKENS, PrefixCache, ProcessorSharing, VLMLatency, bench_env

#: Seconds a loaded machine may add to an asyncio timer.
SLACK = 0.5


async def _finish_times(server: ProcessorSharing, works: list[float]) -> list[float]:
    loop = asyncio.get_running_loop()
    start = loop.time()

    async def one(work: float) -> float:
        await server.serve(work)
        return loop.time() - start

    return list(await asyncio.gather(*(one(w) for w in works)))


async def test_processor_sharing_splits_the_rate_among_jobs_in_service() -> None:
    server = ProcessorSharing(rate=100.0)
    alone = (await _finish_times(server, [10.0]))[0]
    # two jobs of 10 and 30 units: both served at 50/s until the first ends at 0.2 s, the second alone after
    # that (20 units left at 100/s) ends at 0.4 s; the pair takes as long as the same work done sequentially
    small, large = await _finish_times(server, [10.0, 30.0])
    # lower bounds are exact (sharing can only delay); upper bounds leave room for a loaded machine's timers
    assert 0.099 <= alone < 0.1 + SLACK
    assert 0.199 <= small < 0.2 + SLACK and 0.399 <= large < 0.4 + SLACK
    assert server.in_service == 0


async def test_a_cancelled_job_gives_its_share_back() -> None:
    server = ProcessorSharing(rate=100.0)
    loop = asyncio.get_running_loop()
    start = loop.time()
    doomed = asyncio.create_task(server.serve(1000.0))
    survivor = asyncio.create_task(server.serve(20.0))
    await asyncio.sleep(0.1)  # both at 50/s: the survivor has 15 units left
    doomed.cancel()
    await survivor
    assert 0.249 <= loop.time() - start < 0.25 + SLACK and server.in_service == 0


def test_vlm_latency_alone_and_the_bench_environment() -> None:
    model = VLMLatency(prefill_tokens_per_s=6000.0, decode_s_per_token=0.025)
    assert abs(model.seconds_alone(6000, 4) - 1.1) < 1e-9
    env = bench_env()
    assert {"TAB_SIMVLM_PREFILL_TOKENS_PER_S", "TAB_SIMVLM_DECODE_MS_PER_TOKEN", "TAB_VISION_ORACLE_BATCH_COST_S",
            "TAB_VISION_ORACLE_FRAME_COST_S"} <= set(env)
    assert env["TAB_SIMVLM_PREFIX_CACHE_TOKENS"] == str(PREFIX_CACHE_TOKENS)


def test_prefix_cache_reuses_only_a_matching_prefix_in_whole_blocks() -> None:
    cache = PrefixCache(capacity_tokens=10_000)
    system, image_a, image_b = ("<system>t:judge", 40), ("<user>i:aaa", 1200), ("<user>i:bbb", 1200)
    question = ("t:is it a chair?", 9)
    assert cache.cached_tokens([system, image_a, question]) == 0
    cache.insert([system, image_a, question])
    # Same system prompt and image, another question: the first two parts, rounded down to 16-token blocks.
    assert cache.cached_tokens([system, image_a, ("t:is it red?", 5)]) == (40 + 1200) // BLOCK_TOKENS * BLOCK_TOKENS
    # The same image after another system prompt is another prefix: nothing reused.
    assert cache.cached_tokens([("<system>t:other", 40), image_a, question]) == 0
    assert cache.cached_tokens([system, image_b, question]) == 32  # only the system prompt's whole blocks
    # A full hit still computes the last token.
    assert cache.cached_tokens([system, image_a, question]) == 40 + 1200 + 9 - 1


def test_prefix_cache_evicts_the_least_recently_used_beyond_capacity() -> None:
    cache = PrefixCache(capacity_tokens=2500)
    first, second = [("<user>i:1", 1200)], [("<user>i:2", 1200)]
    cache.insert(first)
    cache.insert(second)
    assert cache.cached_tokens(first) > 0  # touches `first`: `second` is now the least recently used
    cache.insert([("<user>i:3", 1200)])
    assert cache.used_tokens <= 2500
    assert cache.cached_tokens(first) > 0 and cache.cached_tokens(second) == 0


async def test_prefill_skips_the_cached_prefix_and_caches_after_it() -> None:
    model = VLMLatency(prefill_tokens_per_s=500.0, decode_s_per_token=0.0, prefix_cache_tokens=10_000)
    parts = [("<system>t:judge", 96), ("<user>i:aaa", 400)]
    loop = asyncio.get_running_loop()
    start = loop.time()
    await model.prefill(496, model.cached_tokens(parts), parts)
    cold = loop.time() - start
    cached = model.cached_tokens(parts)
    start = loop.time()
    await model.prefill(496, cached, parts)
    warm = loop.time() - start
    # cold: 496 tokens at 500/s; warm: one token (2 ms) plus what a loaded machine adds
    assert cached == 495 and 0.99 <= cold < 0.992 + SLACK and warm < SLACK


def test_prefix_cache_clear_empties_it() -> None:
    cache = PrefixCache(capacity_tokens=5000)
    cache.insert([("<user>i:1", 1200)])
    assert cache.clear() == 1200 and cache.used_tokens == 0 and cache.cached_tokens([("<user>i:1", 1200)]) == 0


def test_a_video_costs_its_frame_pairs_and_an_image_its_fixed_count() -> None:
    from tab_sim.vlm.app import _prompt_parts

    three = "data:video/jpeg;base64,QQ==,Qg==,Qw=="
    image = {"type": "image_url", "image_url": {"url": "data:image/jpeg;base64,QQ=="}}
    body = {"messages": [{"role": "system", "content": "abcd" * 10},
                         {"role": "user", "content": [{"type": "video_url", "video_url": {"url": three}}, image]}]}
    parts = _prompt_parts(body, per_image=1200, per_video_frame=384)
    assert [t for _, t in parts] == [10, 384 * 4, 1200]  # three frames padded to four
