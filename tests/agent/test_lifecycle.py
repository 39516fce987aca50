"""The job lifecycle's named moves on a real store, and the saq version its compatibility overrides pin."""

from __future__ import annotations

import inspect
import tomllib
from collections.abc import AsyncIterator
from datetime import UTC, datetime
from importlib.metadata import version
from pathlib import Path

import pytest
from saq.queue.redis import PubSubMultiplexer, RedisQueue

from tab_agent.config import Settings
from tab_agent.jobs import lifecycle
from tab_agent.jobs.lifecycle import IllegalTransition
from tab_agent.jobs.saq_compat import SAQ_VERSION, GroundingQueue, _BackoffMultiplexer
from tab_agent.jobs.store import JobStore, make_store
from tab_schemas.agent import GroundOptions, JobPublic, JobStatus
from tab_schemas.common import ErrorBody

REPO = Path(__file__).resolve().parents[2]


def test_installed_saq_is_the_release_the_overrides_were_written_for() -> None:
    """saq_compat overrides private saq methods: a different saq must be re-read before it is allowed in."""
    assert version("saq") == SAQ_VERSION
    agent = tomllib.loads((REPO / "services/agent/pyproject.toml").read_text())["project"]["dependencies"]
    assert f"saq=={SAQ_VERSION}" in agent
    assert f"saq=={SAQ_VERSION}" in (REPO / "requirements/dev.txt").read_text().split()


@pytest.mark.parametrize("name", ["sweep", "_update", "_retry", "_finish"])
def test_overridden_saq_methods_keep_saqs_signature(name: str) -> None:
    ours = inspect.signature(getattr(GroundingQueue, name))
    theirs = inspect.signature(getattr(RedisQueue, name))
    assert list(ours.parameters) == list(theirs.parameters)


def test_overridden_pubsub_reader_exists_in_saq() -> None:
    assert inspect.iscoroutinefunction(PubSubMultiplexer._start)
    assert _BackoffMultiplexer._start is not PubSubMultiplexer._start


def _job(job_id: str) -> JobPublic:
    return JobPublic(job_id=job_id, scene_id="scene_a", query="the chair", options=GroundOptions(),
                     status=JobStatus.queued, created_at=datetime.now(UTC))


@pytest.fixture
async def store(settings: Settings) -> AsyncIterator[JobStore]:
    store = make_store(settings)
    yield store
    await store.close()


async def test_an_attempt_moves_the_job_only_while_it_owns_it(store: JobStore) -> None:
    await lifecycle.create(store, _job("j1"))
    first = await lifecycle.claim(store, "j1", 1)
    assert first is not None and lifecycle.owns(first, 1)
    assert await lifecycle.claim(store, "j1", 1) is None
    # attempt 1's loss was never recorded: attempt 2 takes over, and attempt 1 can no longer end the job
    assert await lifecycle.claim(store, "j1", 2) is not None
    assert not await lifecycle.still_owns(store, "j1", 1)
    assert not await lifecycle.finish(store, "j1", 1, JobStatus.succeeded, elapsed_s=0.1)
    assert not await lifecycle.requeue(store, "j1", 1, message="late", elapsed_s=0.1)
    assert not await lifecycle.sweep(store, "j1", 1, True)
    assert (await store.get("j1")).status == JobStatus.running
    assert await lifecycle.finish(store, "j1", 2, JobStatus.failed, elapsed_s=0.1,
                                  error=ErrorBody(code="timeout", message="slow"))
    done = await store.get("j1")
    assert (done.status, done.attempts, done.error and done.error.code) == (JobStatus.failed, 2, "timeout")
    assert done.finished_at is not None


async def test_sweep_requeues_or_fails_the_swept_attempt(store: JobStore) -> None:
    await lifecycle.create(store, _job("j2"))
    await lifecycle.claim(store, "j2", 1)
    assert await lifecycle.sweep(store, "j2", 1, True)
    assert (await store.get("j2")).status == JobStatus.queued
    await lifecycle.claim(store, "j2", 2)
    assert await lifecycle.sweep(store, "j2", 2, False)
    failed = await store.get("j2")
    assert failed.status == JobStatus.failed and failed.error is not None
    assert failed.error.code == lifecycle.SWEPT


async def test_only_a_queued_job_is_cancelled_at_once(store: JobStore) -> None:
    await lifecycle.create(store, _job("j3"))
    await lifecycle.claim(store, "j3", 1)
    with pytest.raises(IllegalTransition):
        await lifecycle.cancel_queued(store, "j3")
    await lifecycle.create(store, _job("j4"))
    assert (await lifecycle.cancel_queued(store, "j4")).status == JobStatus.cancelled
    with pytest.raises(ValueError):
        await lifecycle.finish(store, "j4", 1, JobStatus.queued, elapsed_s=0.0)
