"""A worker SIGKILLed mid-job: the heartbeat stops, the sweeper of a restarted worker retries or fails the job."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import httpx

from tab_agent.config import Settings
from tab_agent.main import create_app
from tab_schemas.agent import JobPublic
from tests.agent.helpers import api_client, wait_terminal

REPO = Path(__file__).resolve().parents[2]


def _worker(settings: Settings, log: Path) -> subprocess.Popen[bytes]:
    env = {
        **os.environ,
        "PYTHONPATH": str(REPO),
        "TAB_DATA_DIR": str(settings.data_dir),
        "TAB_AGENT_REDIS_URL": settings.redis_url,
        "TAB_AGENT_KEY_PREFIX": settings.key_prefix,
        "TAB_AGENT_QUEUE_NAME": settings.queue_name,
        "TAB_AGENT_HEARTBEAT_S": "1",
        "TAB_AGENT_SWEEP_INTERVAL_S": "1",
        "TAB_AGENT_SWEEP_ABORT_WAIT_S": "0.2",
        "TAB_AGENT_RETRY_DELAY_S": "0",
        "TAB_AGENT_WORKER_CONCURRENCY": "4",
        "TAB_AGENT_SHUTDOWN_GRACE_S": "0",
        "TAB_AGENT_PIPELINE": "tests.agent.helpers:slow_pipeline",
    }
    with log.open("ab") as out:
        return subprocess.Popen([sys.executable, "-m", "tab_agent.worker"], env=env, stdout=out, stderr=out)


async def _until_running(client: httpx.AsyncClient, job_ids: list[str]) -> None:
    async with asyncio.timeout(20):
        for job_id in job_ids:
            while (await client.get(f"/v1/jobs/{job_id}")).json()["status"] != "running":
                await asyncio.sleep(0.05)


async def _kill_mid_job(settings: Settings, scene_id: str, query: str, log: Path) -> JobPublic:
    """Start a worker, SIGKILL it while it runs the job, start another; return the job's final state."""
    async with api_client(create_app(settings)) as client:
        first = _worker(settings, log)
        second: subprocess.Popen[bytes] | None = None
        try:
            job_id = (await client.post("/v1/ground", json={"scene_id": scene_id, "query": query})).json()["job_id"]
            await _until_running(client, [job_id])
            first.send_signal(signal.SIGKILL)
            first.wait(timeout=5)
            assert (await client.get(f"/v1/jobs/{job_id}")).json()["status"] == "running"
            second = _worker(settings, log)
            return await wait_terminal(client, job_id, timeout_s=30)
        finally:
            for proc in (first, second):
                if proc is not None and proc.poll() is None:
                    proc.terminate()
                    proc.wait(timeout=10)


async def test_killed_worker_job_is_completed_by_a_restarted_worker(
    settings: Settings, scene_id: str, tmp_path: Path
) -> None:
    job = await _kill_mid_job(settings, scene_id, "slow 1.5", tmp_path / "worker.log")
    assert job.status.value == "succeeded" and job.attempts == 2, (tmp_path / "worker.log").read_text()[-2000:]


async def test_killed_worker_on_last_attempt_fails_worker_lost(
    settings: Settings, scene_id: str, tmp_path: Path
) -> None:
    last_try = settings.model_copy(update={"max_attempts": 1})
    job = await _kill_mid_job(last_try, scene_id, "slow 30", tmp_path / "worker.log")
    assert job.status.value == "failed" and job.error is not None, (tmp_path / "worker.log").read_text()[-2000:]
    assert job.error.code == "worker_lost" and job.attempts == 1
