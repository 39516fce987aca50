"""`python -m tab_eval.bench_vlm`: the proxy's own overhead per call and the speed-up of bounded batch concurrency.

Both are measured against the simulated VLM running as a separate process (so its work never shares our GIL):
overhead = wall time of a one-frame /v1/score request through the proxy app minus the time spent waiting for the
server; speed-up = 64 frames one at a time vs. with the bound at 8, the server taking 200 ms per call.
The last stdout line is one JSON object.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np

from tab_vlm.config import Settings
from tab_vlm.main import create_app

FRAMES = 64
SERVER_MS = 200.0
PARSED = {"target_class": "chair", "attributes": ["red"], "conditions": ["next to the table"],
          "scene_feature": "A red chair next to a table."}


def _write_frames(root: Path, n: int) -> list[dict[str, Any]]:
    """ScanNet-sized (1296x968) JPEG frames with some structure, so encoding costs what it would on real data."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:968, 0:1296]
    frames = []
    for i in range(n):
        img = np.stack([(xx + 7 * i) % 256, (yy + 3 * i) % 256, (xx + yy) % 256], axis=-1).astype(np.uint8)
        for _ in range(6):
            x, y = int(rng.integers(0, 1100)), int(rng.integers(0, 800))
            cv2.rectangle(img, (x, y), (x + 150, y + 120), tuple(int(c) for c in rng.integers(0, 255, 3)), -1)
        cv2.imwrite(str(root / f"{i:05d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
        frames.append({"frame": i, "image": f"{i:05d}.jpg"})
    return frames


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _start_sim(root: Path, latency_ms: float) -> tuple[subprocess.Popen[bytes], str]:
    port = _free_port()
    env = {**os.environ, "TAB_SIMVLM_CALL_LATENCY_MS": str(latency_ms), "TAB_SIMVLM_CAPACITY": "64"}
    proc = subprocess.Popen([sys.executable, "-m", "tab_sim.vlm", "--port", str(port), "--data-dir", str(root)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}/v1"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/models", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("simulated VLM did not start")


async def _overhead(root: Path, url: str, frames: list[dict[str, Any]], **settings: Any) -> float:
    """Median ms per call of proxy time not spent waiting for the server (cache off: every image is read)."""
    app = create_app(Settings(TAB_DATA_DIR=root, base_url=url, image_cache_size=0, **settings))
    samples = []
    async with app.router.lifespan_context(app), httpx.AsyncClient(
        transport=httpx.ASGITransport(app), base_url="http://proxy"
    ) as client:
        for i in range(len(frames) + 10):
            frame = frames[i % len(frames)]
            start = time.perf_counter()
            response = await client.post("/v1/score", json={"query": "the red chair next to the table",
                                                            "parsed": PARSED, "frames": [frame]})
            wall_ms = (time.perf_counter() - start) * 1000.0
            response.raise_for_status()
            if i >= 10:
                samples.append(wall_ms - response.json()["accounting"]["latency_ms"])
    return statistics.median(samples)


async def _batch_seconds(root: Path, url: str, frames: list[dict[str, Any]], concurrency: int) -> float:
    app = create_app(Settings(TAB_DATA_DIR=root, base_url=url, concurrency=concurrency))
    async with app.router.lifespan_context(app), httpx.AsyncClient(
        transport=httpx.ASGITransport(app), base_url="http://proxy", timeout=120
    ) as client:
        start = time.perf_counter()
        response = await client.post("/v1/scene-filter", json={"query": "the red chair", "parsed": PARSED,
                                                               "frames": frames})
        response.raise_for_status()
        return time.perf_counter() - start


async def _main(root: Path) -> dict[str, Any]:
    frames = _write_frames(root, FRAMES)
    fast, fast_url = _start_sim(root, 0.0)
    slow, slow_url = _start_sim(root, SERVER_MS)
    try:
        overhead = await _overhead(root, fast_url, frames)
        overhead_resized = await _overhead(root, fast_url, frames, max_pixels=640 * 480)
        sequential = await _batch_seconds(root, slow_url, frames, 1)
        batched = await _batch_seconds(root, slow_url, frames, 8)
    finally:
        for proc in (fast, slow):
            proc.terminate()
            proc.wait(timeout=10)
    return {
        "overhead_ms_per_call": round(overhead, 2),
        "overhead_ms_per_call_resized": round(overhead_resized, 2),
        "batch_speedup": round(sequential / batched, 2),
        "sequential_s": round(sequential, 2),
        "batch_s": round(batched, 2),
        "frames": FRAMES,
        "concurrency": 8,
        "server_ms_per_call": SERVER_MS,
        "image": "1296x968 JPEG",
    }


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="tab-vlm-bench-") as tmp:
        result = asyncio.run(_main(Path(tmp)))
    sys.stdout.write(json.dumps(result) + "\n")


if __name__ == "__main__":
    main()
