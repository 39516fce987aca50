"""`agent-retention`: apply the data root's retention policy once (a CronJob or cron runs it, e.g. hourly).

The job store says which jobs are live (queued or running): their folders are never deleted. If Redis cannot
be reached no job folder is deleted at all (only cache entries), since liveness is then unknown.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys

from tab_agent.config import Settings
from tab_agent.jobs.store import JobNotFound, JobStore, make_store
from tab_common.logging import configure_logging
from tab_common.retention import Budget, Policy, Unit, delete, plan, scan
from tab_schemas.agent import JobStatus

log = logging.getLogger(__name__)
GB = 1024**3
LIVE = frozenset({JobStatus.queued, JobStatus.running})


def policy(settings: Settings) -> Policy:
    def budget(age_h: float | None, size_gb: float | None) -> Budget:
        return Budget(None if age_h is None else age_h * 3600, None if size_gb is None else int(size_gb * GB))

    return Policy(
        jobs=budget(settings.retention_jobs_max_age_h, settings.retention_jobs_max_gb),
        cache=budget(settings.retention_cache_max_age_h, settings.retention_cache_max_gb),
        min_age_s=settings.retention_min_age_s,
    )


async def live_jobs(store: JobStore, job_ids: list[str]) -> set[str]:
    """The ids among `job_ids` whose job is queued or running; an expired or unknown job is not live."""
    live: set[str] = set()
    for job_id in job_ids:
        try:
            job = await store.get(job_id)
        except JobNotFound:
            continue
        if job.status in LIVE:
            live.add(job_id)
    return live


async def run(settings: Settings, *, dry_run: bool = False) -> dict[str, object]:
    """One retention pass; returns a summary (what was, or with `dry_run` would be, deleted)."""
    units = scan(settings.data_dir)
    store = make_store(settings)
    try:
        live = await live_jobs(store, [u.key for u in units if u.kind == "job"])
        jobs_known = True
    except Exception as exc:  # redis-py raises its own hierarchy; without liveness no job folder may go
        log.warning("job store unreachable (%s): keeping every job folder", type(exc).__name__)
        live, jobs_known = set(), False
    finally:
        await store.close()
    candidates: list[Unit] = [u for u in units if jobs_known or u.kind == "cache"]
    doomed = plan(candidates, policy(settings), live)
    freed = 0 if dry_run else delete(settings.data_dir, doomed)
    summary: dict[str, object] = {
        "dry_run": dry_run, "jobs_deleted": sum(u.kind == "job" for u in doomed),
        "cache_deleted": sum(u.kind == "cache" for u in doomed), "bytes_freed": freed,
        "live_jobs_kept": len(live), "job_store_reachable": jobs_known,
    }
    log.info("retention pass done", extra=summary)
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="agent-retention", description=__doc__)
    parser.add_argument("--dry-run", action="store_true", help="report what would be deleted, delete nothing")
    args = parser.parse_args(argv)
    settings = Settings()
    configure_logging("agent-retention", settings.log_level, settings.log_json)
    summary = asyncio.run(run(settings, dry_run=args.dry_run))
    sys.stdout.write(json.dumps(summary) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
