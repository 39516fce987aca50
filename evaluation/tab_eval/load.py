"""`make bench-load`: many jobs submitted at once and many SSE followers on one private stack.

The stack is the chaos suite's (secure mode, two vision replicas, a synthetic scene). All jobs are posted
concurrently, `--followers` of them are followed over SSE to their terminal event, the rest polled. Reported:
completed, lost (404 or unfinished at the deadline), duplicated (a job id returned twice, or the tenant's job
list longer than the jobs submitted), p50/p95 of submit-to-finish and of run time (the job's own timestamps),
followers that saw their terminal event, and the 5xx answers seen. The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from httpx_sse import aconnect_sse

from tab_eval.chaos import DEFAULT_ROOT, SCENE, TERMINAL, chaos_stack
from tab_schemas.agent import JobPublic
from tab_schemas.endpoints import API_PREFIX

log = logging.getLogger(__name__)


class Counter:
    def __init__(self) -> None:
        self.five_xx = 0

    async def __call__(self, response: httpx.Response) -> None:
        if response.status_code >= 500:
            self.five_xx += 1


async def _post(client: httpx.AsyncClient, body: dict[str, Any]) -> str | None:
    for _ in range(20):
        answer = await client.post(f"{API_PREFIX}/ground", json=body)
        if answer.status_code == 202:
            return str(answer.json()["job_id"])
        if answer.status_code not in (429, 503):
            log.warning("submit answered %s: %s", answer.status_code, answer.text[:200])
            return None
        await asyncio.sleep(float(answer.headers.get("Retry-After", "1")))
    return None


async def _follow(client: httpx.AsyncClient, job_id: str, deadline: float) -> bool:
    """True once the job's stream delivered its terminal status event."""
    try:
        async with asyncio.timeout(max(1.0, deadline - time.monotonic())):
            async with aconnect_sse(client, "GET", f"{API_PREFIX}/jobs/{job_id}/events") as source:
                async for event in source.aiter_sse():
                    if event.event == "status" and json.loads(event.data)["data"].get("terminal"):
                        return True
    except (TimeoutError, httpx.HTTPError):
        return False
    return False


async def _final(client: httpx.AsyncClient, job_id: str, deadline: float) -> JobPublic | None:
    while time.monotonic() < deadline:
        answer = await client.get(f"{API_PREFIX}/jobs/{job_id}")
        if answer.status_code == 404:
            return None
        if answer.status_code == 200:
            job = JobPublic.model_validate(answer.json())
            if job.status.value in TERMINAL:
                return job
        await asyncio.sleep(1.0)
    return None


async def _listed_since(client: httpx.AsyncClient, since: datetime) -> set[str]:
    """Ids of the tenant's jobs created since `since` (the stack's Redis keeps earlier runs' jobs: AOF)."""
    listed: set[str] = set()
    cursor: str | None = None
    while True:
        params = {"limit": 100, **({"cursor": cursor} if cursor else {})}
        page = (await client.get(f"{API_PREFIX}/jobs", params=params)).json()
        jobs = [JobPublic.model_validate(j) for j in page["data"]]
        listed.update(j.job_id for j in jobs if j.created_at >= since)
        cursor = page.get("next_cursor")
        if not cursor or (jobs and jobs[-1].created_at < since):
            return listed


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 2) if values else None


async def run_load(base_url: str, key: str, queries: list[str], jobs: int, followers: int,
                   deadline_s: float) -> dict[str, Any]:
    counter = Counter()
    limits = httpx.Limits(max_connections=jobs + followers + 20)
    async with httpx.AsyncClient(base_url=base_url, headers={"Authorization": f"Bearer {key}"}, limits=limits,
                                 timeout=httpx.Timeout(120, connect=10), event_hooks={"response": [counter]}) as c:
        started, since = time.monotonic(), datetime.now(UTC)
        bodies = [{"scene_id": SCENE.scene_id, "query": queries[i % len(queries)], "options": {"seed": i}}
                  for i in range(jobs)]
        ids = await asyncio.gather(*(_post(c, b) for b in bodies))
        submitted = [i for i in ids if i is not None]
        submit_s = time.monotonic() - started
        deadline = time.monotonic() + deadline_s
        followed = await asyncio.gather(*(_follow(c, j, deadline) for j in submitted[:followers]))
        finals = await asyncio.gather(*(_final(c, j, deadline) for j in submitted))
        listed = await _listed_since(c, since)
    done = [j for j in finals if j is not None]
    to_finish = [(j.finished_at - j.created_at).total_seconds() for j in done if j.finished_at]
    run_time = [(j.finished_at - j.started_at).total_seconds() for j in done if j.finished_at and j.started_at]
    return {
        "bench": "load",
        "jobs": jobs,
        "submitted": len(submitted),
        "completed": sum(j.status.value == "succeeded" for j in done),
        "failed": sum(j.status.value != "succeeded" for j in done),
        "lost": len(submitted) - len(done),
        "duplicated": (len(submitted) - len(set(submitted))) + max(0, len(listed) - len(set(submitted))),
        "followers": min(followers, len(submitted)),
        "followers_saw_end": sum(followed),
        "submit_all_s": round(submit_s, 2),
        "p50_submit_to_finish_s": _pct(to_finish, 50),
        "p95_submit_to_finish_s": _pct(to_finish, 95),
        "p50_run_s": _pct(run_time, 50),
        "p95_run_s": _pct(run_time, 95),
        "five_xx": counter.five_xx,
        "wall_s": round(time.monotonic() - started, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=200)
    parser.add_argument("--followers", type=int, default=150)
    parser.add_argument("--workers", type=int, default=16, help="jobs one agent-worker runs at once")
    parser.add_argument("--deadline-s", type=float, default=1200.0)
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    # the default heartbeat: the chaos stack's 3 s misjudges a busy worker as lost under this load
    env = {"TAB_AGENT_WORKER_CONCURRENCY": str(args.workers), "TAB_AGENT_HEARTBEAT_S": "10",
           "TAB_AGENT_TENANT_MAX_JOBS_IN_FLIGHT": str(args.jobs * 2), "TAB_AGENT_JOB_TIMEOUT_S": "1800"}
    with chaos_stack(args.root, tool_timeout_s=120, env=env) as cs:
        key = cs.client.http.headers["Authorization"].removeprefix("Bearer ")
        summary = asyncio.run(run_load(cs.stack.urls["agent"], key, cs.queries, args.jobs, args.followers,
                                       args.deadline_s))
    summary["worker_concurrency"] = args.workers
    sys.stdout.write(json.dumps(summary) + "\n")
    return 0 if summary["lost"] == 0 and summary["duplicated"] == 0 and summary["five_xx"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
