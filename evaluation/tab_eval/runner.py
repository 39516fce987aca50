"""Batch evaluation against a running agent: register missing scenes, submit each query with an Idempotency-Key,
follow its job, append one results row.

Resumable by construction: rows are appended and flushed one by one, and a rerun skips every query whose key is
already in the results file. Bounded concurrency keeps `concurrency` jobs in flight.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import time
import uuid
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
from pydantic import ValidationError
from tenacity import AsyncRetrying, retry_if_exception, stop_after_attempt, wait_exponential
from tqdm import tqdm

from tab_eval import metrics
from tab_eval.datasets import EvalQuery, GTIndex
from tab_eval.records import ResultRecord, ResultsWriter, read_results
from tab_schemas.agent import TERMINAL_STATUSES, GroundAccepted, GroundOptions, GroundRequest, JobPublic, JobStatus
from tab_schemas.endpoints import API_PREFIX
from tab_schemas.scene import SceneRegisterRequest

log = logging.getLogger(__name__)

RETRY_STATUSES = frozenset({429, 502, 503, 504})


@dataclass
class EvalConfig:
    """Where the agent is and how hard to drive it."""

    base_url: str = "http://127.0.0.1:8000"
    concurrency: int = 4
    options: GroundOptions = field(default_factory=GroundOptions)
    poll_interval_s: float = 0.1
    job_timeout_s: float = 900.0
    headers: dict[str, str] = field(default_factory=dict)
    progress: bool = True
    transport: httpx.AsyncBaseTransport | None = None  # tests pass an in-process agent
    scan_root: str | None = None  # data-root folder of scans by scene id: unregistered scenes are registered
    max_frames: int | None = 300  # frames kept when registering (the paper's 300)
    proposals: str | None = None  # proposals file per scene, "{scene_id}" substituted, e.g. for matched metrics
    run_id: str = field(default_factory=lambda: uuid.uuid4().hex)  # Idempotency-Key prefix; kept on resume


@dataclass
class EvalOutcome:
    """What one `run_eval` call did."""

    submitted: int
    skipped: int
    records: list[ResultRecord]


def _retryable(exc: BaseException) -> bool:
    if isinstance(exc, httpx.HTTPStatusError):
        return exc.response.status_code in RETRY_STATUSES
    return isinstance(exc, httpx.TransportError)


async def _request(client: httpx.AsyncClient, method: str, url: str, **kw: Any) -> httpx.Response:
    """One API call, retried on transport errors and 429/5xx back-pressure (the agent's `Busy`)."""
    async for attempt in AsyncRetrying(
        retry=retry_if_exception(_retryable),
        wait=wait_exponential(multiplier=0.2, max=5),
        stop=stop_after_attempt(8),
        reraise=True,
    ):
        with attempt:
            resp = await client.request(method, url, **kw)
            if resp.status_code in RETRY_STATUSES:
                resp.raise_for_status()
            return resp
    raise AssertionError("unreachable")


def _error_code(resp: httpx.Response) -> str:
    try:
        return str(resp.json()["error"]["code"])
    except (ValueError, KeyError, TypeError):
        return f"http_{resp.status_code}"


def build_record(
    q: EvalQuery, gt_box: list[float], job: JobPublic | None, wall_s: float, error: str | None = None
) -> ResultRecord:
    """One results row: the reference's columns, then job id, accounting, timings and the failure reason."""
    pred: list[float] | str = "N/A"
    matched: list[float] | None = None
    if job is not None and job.status == JobStatus.succeeded and job.result is not None:
        pred = job.result.aabb.as_list()
        if job.result.snapped_box is not None:
            matched = job.result.snapped_box.box
    iou = metrics.iou_3d(pred, gt_box) if isinstance(pred, list) else 0.0
    reason = error
    if reason is None and job is not None and job.error is not None:
        reason = job.error.code
    if reason is None:
        failure = metrics.classify_failure(iou if isinstance(pred, list) else None)
        reason = failure.value if failure else None
    return ResultRecord(
        scene_id=q.scene_id,
        object_id=q.object_id,
        query=q.description,
        type=q.type,
        easy_or_hard=q.easy_or_hard,
        dep_or_indep=q.dep_or_indep,
        gt_bbox=gt_box,
        pred_bbox=pred,
        iou=iou,
        matched_bbox=matched,
        matched_iou=None if matched is None else metrics.iou_3d(matched, gt_box),
        query_id=q.query_id,
        benchmark=q.benchmark,
        object_name=q.object_name,
        type_scanrefer=q.type_scanrefer,
        job_id=job.job_id if job else None,
        status=str(job.status) if job else "not_submitted",
        failure_reason=reason,
        accounting=job.accounting.model_dump() if job else None,
        timings=job.timings if job else None,
        wall_s=wall_s,
        job_s=_job_seconds(job),
    )


def _job_seconds(job: JobPublic | None) -> float | None:
    """Server-side start-to-finish time: free of the client's polling granularity and of the queue wait (a job
    waiting for a free worker slot is not slower, the queue is longer)."""
    if job is None or job.finished_at is None or job.started_at is None:
        return None
    return (job.finished_at - job.started_at).total_seconds()


async def ground_one(client: httpx.AsyncClient, q: EvalQuery, cfg: EvalConfig) -> tuple[JobPublic | None, str | None]:
    """Submit one query and poll its job to a terminal state; (job, None) or (None/job, failure code)."""
    body = GroundRequest(scene_id=q.scene_id, query=q.description, options=cfg.options)
    key = {"Idempotency-Key": idempotency_key(cfg.run_id, q.query_id)}  # the same on every retry of this POST
    resp = await _request(client, "POST", f"{API_PREFIX}/ground", json=body.model_dump(mode="json"), headers=key)
    if resp.status_code >= 400:
        return None, _error_code(resp)
    accepted = GroundAccepted.model_validate(resp.json())
    deadline = time.monotonic() + cfg.job_timeout_s
    delay = cfg.poll_interval_s
    while True:
        resp = await _request(client, "GET", f"{API_PREFIX}/jobs/{accepted.job_id}")
        if resp.status_code >= 400:
            return None, _error_code(resp)
        job = JobPublic.model_validate(resp.json())
        if job.status in TERMINAL_STATUSES:
            return job, None
        if time.monotonic() > deadline:
            await _request(client, "POST", f"{API_PREFIX}/jobs/{accepted.job_id}/cancel")
            return job, "eval_timeout"
        await asyncio.sleep(delay)
        delay = min(delay * 1.5, 0.5)


def idempotency_key(run_id: str, query_id: str) -> str:
    """One key per (run, query): a retried POST returns the first job; a resumed run keeps its run id."""
    return f"tab-eval-{run_id[:32]}-{hashlib.sha256(query_id.encode()).hexdigest()[:32]}"


async def ensure_scenes(client: httpx.AsyncClient, scene_ids: Iterable[str], cfg: EvalConfig) -> dict[str, str]:
    """Register every needed scene the agent does not know, from `cfg.scan_root/<scene_id>`.

    Returns {scene_id: error code} for scenes that stay unavailable (their queries then become failed rows
    with that code, as a missing scene would); without `scan_root` unknown scenes are left to the agent's 404.
    """
    failed: dict[str, str] = {}
    if cfg.scan_root is None:
        return failed
    for sid in sorted(set(scene_ids)):
        try:
            body = SceneRegisterRequest(
                scene_id=sid, path=f"{cfg.scan_root}/{sid}", max_frames=cfg.max_frames,
                proposals=cfg.proposals.replace("{scene_id}", sid) if cfg.proposals else None,
            )
        except ValidationError:
            failed[sid] = "scene_id_invalid"
            continue
        resp = await _request(client, "GET", f"{API_PREFIX}/scenes/{sid}")
        if resp.status_code == 200:
            continue
        if resp.status_code != 404:
            failed[sid] = _error_code(resp)
            continue
        payload = body.model_dump(mode="json", exclude_none=True)
        resp = await _request(client, "POST", f"{API_PREFIX}/scenes", json=payload)
        if resp.status_code >= 400:
            failed[sid] = f"scene_register_failed:{_error_code(resp)}"
            log.warning("registering %s from %s failed: %s", sid, body.path, failed[sid])
    return failed


def check_ground_truth(queries: Iterable[EvalQuery], gt: GTIndex) -> None:
    """Refuse to start when a query's target has no GT box: every row needs `gt_bbox`."""
    missing = sorted({f"{q.scene_id}/{q.object_id}" for q in queries if not _has_box(gt, q)})
    if missing:
        raise ValueError(f"no GT box for {len(missing)} targets (pass --gt): {', '.join(missing[:5])}")


def _has_box(gt: GTIndex, q: EvalQuery) -> bool:
    try:
        gt[q.scene_id].box(q.object_id)
    except KeyError:
        return False
    return True


async def run_eval(queries: list[EvalQuery], gt: GTIndex, results: Path, cfg: EvalConfig) -> EvalOutcome:
    """Run every query not yet in `results`, `cfg.concurrency` at a time, appending rows as they finish."""
    check_ground_truth(queries, gt)
    done = {r.key() for r in read_results(results)} if results.exists() else set()
    todo = [q for q in queries if q.query_id not in done]
    writer = ResultsWriter(results)
    records: list[ResultRecord] = []
    sem = asyncio.Semaphore(max(1, cfg.concurrency))
    bar = tqdm(total=len(queries), initial=len(queries) - len(todo), disable=not cfg.progress, unit="query")
    limits = httpx.Limits(max_connections=cfg.concurrency * 2 + 2)
    timeout = httpx.Timeout(60.0, connect=10.0)
    async with httpx.AsyncClient(
        base_url=cfg.base_url, headers=cfg.headers, limits=limits, timeout=timeout, transport=cfg.transport
    ) as client:

        unavailable = await ensure_scenes(client, [q.scene_id for q in todo], cfg) if todo else {}

        async def one(q: EvalQuery) -> None:
            async with sem:
                start = time.perf_counter()
                job, error = None, unavailable.get(q.scene_id)
                try:
                    if error is None:
                        job, error = await ground_one(client, q, cfg)
                except httpx.HTTPError as exc:
                    job, error = None, f"eval_http_error:{type(exc).__name__}"
                record = build_record(q, gt[q.scene_id].box(q.object_id), job, time.perf_counter() - start, error)
                writer.write(record)
                records.append(record)
                bar.update(1)

        try:
            await asyncio.gather(*(one(q) for q in todo))
        finally:
            writer.close()
            bar.close()
    return EvalOutcome(submitted=len(todo), skipped=len(queries) - len(todo), records=records)


__all__ = [
    "EvalConfig",
    "EvalOutcome",
    "build_record",
    "check_ground_truth",
    "ensure_scenes",
    "ground_one",
    "idempotency_key",
    "run_eval",
]
