"""The proxy's HTTP behaviour against the simulated VLM: concurrency bound, garbled replies, slow or dead servers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx

from tab_sim.vlm.config import SimVLMSettings
from tests.vlm.conftest import proxy_over_socket, proxy_with_sim

PARSED = {"target_class": "chair", "attributes": [], "conditions": [], "scene_feature": "A chair."}


def _frames(n: int) -> list[dict[str, Any]]:
    return [{"frame": i, "image": f"f{i:02d}.jpg"} for i in range(n)]


async def test_64_frames_with_bound_8_never_exceed_8_in_flight(frames_root: Path) -> None:
    sim = SimVLMSettings(data_dir=frames_root, call_latency_ms=20, capacity=64)
    async with proxy_with_sim(frames_root, sim=sim, concurrency=8) as (client, sim_app):
        response = await client.post("/v1/scene-filter", json={"query": "a chair", "parsed": PARSED,
                                                               "frames": _frames(64)})
        assert response.status_code == 200, response.text
        body = response.json()
        assert [r["frame"] for r in body["results"]] == list(range(64))
        assert all(r["status"] == "ok" for r in body["results"])
        stats = sim_app.state.stats.as_dict()
        assert stats["calls"] == 64
        assert stats["peak_in_flight"] == 8
        assert body["accounting"]["model_calls"] == 64 and body["accounting"]["images"] == 64


async def test_garbage_reply_is_retried_once_then_reported_unparseable(frames_root: Path) -> None:
    sim = SimVLMSettings(data_dir=frames_root, unparseable_rate=1.0, unparseable_style="garbage")
    async with proxy_with_sim(frames_root, sim=sim) as (client, _):
        response = await client.post("/v1/score", json={"query": "a chair", "parsed": PARSED, "frames": _frames(2)})
        assert response.status_code == 200
        body = response.json()
        for result in body["results"]:
            assert result["status"] == "unparseable" and result["score"] is None and result["raw"]
        assert body["accounting"]["model_calls"] == 4 and body["accounting"]["retries"] == 2


async def test_fenced_and_prose_replies_are_parsed(frames_root: Path) -> None:
    for style in ("fenced", "prose"):
        sim = SimVLMSettings(data_dir=frames_root, unparseable_rate=1.0, unparseable_style=style)
        async with proxy_with_sim(frames_root, sim=sim) as (client, _):
            response = await client.post("/v1/score", json={"query": "a chair", "parsed": PARSED,
                                                            "frames": _frames(1)})
            result = response.json()["results"][0]
            assert (result["status"], result["is_present"], result["score"]) == ("ok", False, 0.0), style
            assert response.json()["accounting"]["model_calls"] == 1


async def test_accounting_carries_usage_tokens_and_metrics_totals(frames_root: Path) -> None:
    async with proxy_with_sim(frames_root) as (client, _):
        response = await client.post("/v1/verify-track", json={
            "query": "a chair", "parsed": PARSED, "reference_clip": _frames(3)[:2], "candidate": _frames(3)[2]})
        acc = response.json()["accounting"]
        assert acc["model_calls"] == 1 and acc["images"] == 3 and acc["frames"] == 3
        # the two-frame clip goes as one video (2 x 384 tokens), the candidate as an image (1,200), plus the text
        assert acc["prompt_tokens"] > 2 * 384 + 1200 and acc["completion_tokens"] >= 1
        metrics = (await client.get("/metrics")).text
        assert 'tab_vlm_model_calls_total{kind="verify_track"}' in metrics
        assert 'tab_vlm_images_total{kind="verify_track"}' in metrics


async def test_slow_server_times_out_as_503_with_retry_after(frames_root: Path, live_sim: Any) -> None:
    server = live_sim(SimVLMSettings(data_dir=frames_root, extra_latency_ms=1500))
    async with proxy_over_socket(frames_root, server.url, timeout_s=0.3, retry_after_s=7) as client:
        response = await client.post("/v1/scene-filter", json={"query": "a chair", "parsed": PARSED,
                                                               "frames": _frames(3)})
    assert response.status_code == 503
    assert response.json()["error"]["code"] == "vlm_unavailable"
    assert response.headers["Retry-After"] == "7"


async def test_dead_server_is_503(frames_root: Path) -> None:
    async with proxy_over_socket(frames_root, "http://127.0.0.1:9/v1", connect_timeout_s=0.5) as client:
        response = await client.post("/v1/parse-query", json={"query": "the chair"})
        assert response.status_code == 503 and response.json()["error"]["code"] == "vlm_unavailable"
        assert "Retry-After" in response.headers
        ready = await client.get("/readyz")
        assert ready.status_code == 503 and ready.json()["checks"][0]["ok"] is False


async def test_bad_input_is_422_and_missing_image_is_404(frames_root: Path) -> None:
    async with proxy_with_sim(frames_root) as (client, sim_app):
        empty = await client.post("/v1/score", json={"query": "a chair", "parsed": PARSED, "frames": []})
        assert empty.status_code == 422 and empty.json()["error"]["code"] == "validation_error"
        escape = await client.post("/v1/score", json={"query": "x", "parsed": PARSED,
                                                      "frames": [{"frame": 0, "image": "../etc/passwd"}]})
        assert escape.status_code == 422
        missing = await client.post("/v1/score", json={"query": "x", "parsed": PARSED,
                                                       "frames": [{"frame": 0, "image": "nope.jpg"}]})
        assert missing.status_code == 404 and missing.json()["error"]["code"] == "artifact_not_found"
        dup = await client.post("/v1/select-mark", json={
            "query": "x", "parsed": PARSED, "image": _frames(1)[0],
            "marks": [{"id": 0, "box_xyxy": [0, 0, 5, 5]}, {"id": 0, "box_xyxy": [1, 1, 5, 5]}]})
        assert dup.status_code == 422
        assert sim_app.state.stats.calls == 0


async def test_chat_step_reaches_the_planner_policy(frames_root: Path) -> None:
    async with proxy_with_sim(frames_root) as (client, _):
        response = await client.post("/v1/chat", json={"messages": [
            {"role": "system", "content": "You are an intelligent assistant capable of calling external tools."},
            {"role": "user", "content": "Query: the chair"}]})
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["content"] and body["accounting"]["model_calls"] == 1


async def test_sim_answers_501_without_a_policy_module(frames_root: Path, monkeypatch: Any) -> None:
    import tab_sim.vlm.app as sim_app_module

    monkeypatch.setattr(sim_app_module, "_planner_reply", lambda messages, knowledge: None)
    async with proxy_with_sim(frames_root) as (client, _):
        response = await client.post("/v1/chat", json={"messages": [{"role": "user", "content": "hi"}]})
    assert response.status_code == 502 and response.json()["error"]["code"] == "vlm_rejected"


async def test_models_listing_over_http(frames_root: Path, live_sim: Any) -> None:
    server = live_sim(SimVLMSettings(data_dir=frames_root))
    async with httpx.AsyncClient() as client:
        models = (await client.get(f"{server.url}/models")).json()
    assert models["data"][0]["id"] == "simulated-vlm"
