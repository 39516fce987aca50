"""The shared data root: its permission contract across uids, and retention (what goes, what always stays)."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

import pytest

from tab_agent.config import Settings
from tab_agent.jobs.store import make_store
from tab_agent.retention import run
from tab_common.artifacts import FILE_MODE, atomic_write_bytes
from tab_common.retention import Budget, Policy, plan, scan
from tab_schemas.agent import GroundOptions, JobPublic, JobStatus
from tests.utils.redis_server import RedisProcess

REPO = Path(__file__).resolve().parents[2]
HOUR = 3600.0
MB = 1024**2


def test_artifacts_are_group_readable_whatever_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o077)
    try:
        atomic_write_bytes(tmp_path / "jobs" / "j1" / "result.json", b"{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "jobs" / "j1" / "result.json").stat().st_mode) == FILE_MODE == 0o640


# One service writes a job's folder, another (other uid, same group) adds to it and reads what the first wrote.
_WRITER = """
import os, sys
from pathlib import Path
from tab_common.artifacts import apply_data_umask, atomic_write_bytes
os.setgroups([]); os.setgid(10001); os.setuid(int(sys.argv[2]))
apply_data_umask()
root = Path(sys.argv[1])
atomic_write_bytes(root / "jobs" / "j1" / f"from-{sys.argv[2]}.bin", b"x")
print(sorted(p.read_bytes().decode() for p in (root / "jobs" / "j1").iterdir()))
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run the writers under two other uids")
def test_services_with_different_uids_share_the_data_root_through_its_group() -> None:
    # pytest's tmp_path sits in a root-only folder; the writers must be able to reach the data root.
    with tempfile.TemporaryDirectory(prefix="tab-data-root-") as top:
        Path(top).chmod(0o755)
        _share_between_uids(Path(top) / "data")


def _share_between_uids(root: Path) -> None:
    root.mkdir()
    os.chown(root, 0, 10001)
    root.chmod(0o2770)  # what the images (install -m 2770) and Kubernetes' fsGroup set up
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "shared" / "common"),
                                                           str(REPO / "shared" / "schemas")])}
    for uid in ("10001", "10002"):
        proc = subprocess.run([sys.executable, "-c", _WRITER, str(root), uid], capture_output=True, text=True,
                              env=env, timeout=60)
        assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "['x', 'x']"
    folder = root / "jobs" / "j1"
    assert folder.stat().st_gid == 10001 and stat.S_IMODE(folder.stat().st_mode) == 0o2770
    assert {p.stat().st_uid for p in folder.iterdir()} == {10001, 10002}


def _fill(root: Path, rel: str, size: int, age_s: float, now: float) -> Path:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\0" * size)
    os.utime(path, (now - age_s, now - age_s))
    return path


def test_plan_deletes_old_then_oldest_over_budget_and_never_live_or_recent(tmp_path: Path) -> None:
    now = time.time()
    for job, age_h in (("old", 300), ("week", 100), ("day", 30), ("live-old", 400), ("fresh", 0.1)):
        _fill(tmp_path, f"jobs/{job}/result.json", 10 * MB, age_h * HOUR, now)
    for frame, age_h in (("00001", 50), ("00002", 40), ("00003", 20), ("00004", 0.2)):
        _fill(tmp_path, f"cache/vision/s1/oracle/segment/{frame}/k.json", 1 * MB, age_h * HOUR, now)
        _fill(tmp_path, f"cache/vision/s1/oracle/segment/{frame}/k_000.png", 1 * MB, age_h * HOUR, now)
    policy = Policy(jobs=Budget(max_age_s=200 * HOUR, max_bytes=25 * MB),
                    cache=Budget(max_age_s=None, max_bytes=4 * MB), min_age_s=HOUR)
    doomed = plan(scan(tmp_path), policy, live_jobs={"live-old"}, now=now)
    names = {u.path.name for u in doomed}
    # Jobs: "old" is past 200 h; then 40 MB total (30 MB of it live or fresh) > 25 MB, so "week" and "day" go
    # too; "live-old" (older than everything) and "fresh" stay although that leaves the budget exceeded.
    assert {u.key for u in doomed if u.kind == "job"} == {"old", "week", "day"}
    # Cache: 8 MB > 4 MB: the two oldest frames go (masks with their entry); the young one is untouchable.
    assert names - {"old", "week", "day"} == {"00001", "00002"}
    assert [u.newest_mtime for u in doomed] == sorted(u.newest_mtime for u in doomed)


@pytest.mark.parametrize("age_h", [None, 1000])
def test_a_live_job_is_kept_at_any_age_and_any_budget(tmp_path: Path, age_h: float | None) -> None:
    now = time.time()
    _fill(tmp_path, "jobs/running/trace.json", 10 * MB, 5000 * HOUR, now)
    policy = Policy(jobs=Budget(max_age_s=age_h and age_h * HOUR, max_bytes=1), cache=Budget(None, None), min_age_s=0)
    assert plan(scan(tmp_path), policy, live_jobs={"running"}, now=now) == []
    assert [u.key for u in plan(scan(tmp_path), policy, live_jobs=set(), now=now)] == ["running"]


def test_symlinks_are_not_followed_or_counted(tmp_path: Path) -> None:
    now = time.time()
    outside = _fill(tmp_path, "elsewhere/big.bin", 5 * MB, 0, now)
    _fill(tmp_path, "data/jobs/j/result.json", 10, 500 * HOUR, now)
    (tmp_path / "data" / "jobs" / "j" / "link").symlink_to(outside)
    (tmp_path / "data" / "jobs" / "linked-job").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    units = scan(tmp_path / "data")
    assert [(u.key, u.size_bytes) for u in units] == [("j", 10)]


async def test_retention_pass_fills_past_limits_and_keeps_live_jobs(tmp_path: Path, redis_server: RedisProcess) -> None:
    root = tmp_path / "data"
    now = time.time()
    prefix = f"ret{os.getpid()}"
    settings = Settings(
        redis_url=redis_server.url, key_prefix=prefix, retention_jobs_max_age_h=24, retention_jobs_max_gb=None,
        retention_cache_max_age_h=None, retention_cache_max_gb=2 / 1024, retention_min_age_s=600,
    )
    settings = settings.model_copy(update={"data_dir": root})
    store = make_store(settings)
    ids = {}
    for name in ("queued", "running", "succeeded", "failed"):
        ids[name] = f"job-{name}"
        await store.create(JobPublic(job_id=ids[name], scene_id="s1", query="the chair", options=GroundOptions(),
                                     status=JobStatus(name), created_at=datetime.now(UTC)))
        _fill(root, f"jobs/{ids[name]}/result.json", 1000, 100 * HOUR, now)
    _fill(root, "jobs/expired-long-ago/result.json", 1000, 100 * HOUR, now)
    _fill(root, "jobs/just-written/result.json", 1000, 60, now)
    for frame, age_h in (("00001", 50), ("00002", 40), ("00003", 2)):
        _fill(root, f"cache/vision/s1/oracle/segment/{frame}/k.json", MB, age_h * HOUR, now)
    await store.close()

    dry = await run(settings, dry_run=True)
    assert dry["jobs_deleted"] == 3 and (root / "jobs" / ids["succeeded"]).exists()
    summary = await run(settings)

    left = {p.name for p in (root / "jobs").iterdir()}
    assert left == {ids["queued"], ids["running"], "just-written"}
    assert summary["jobs_deleted"] == 3 and summary["live_jobs_kept"] == 2 and summary["job_store_reachable"]
    frames = {p.name for p in (root / "cache" / "vision" / "s1" / "oracle" / "segment").iterdir()}
    assert frames == {"00002", "00003"}  # 3 MB > 2 MB: only the oldest goes


async def test_retention_keeps_every_job_folder_when_the_job_store_is_down(tmp_path: Path) -> None:
    root = tmp_path / "data"
    now = time.time()
    _fill(root, "jobs/maybe-running/result.json", 1000, 1000 * HOUR, now)
    _fill(root, "cache/vision/s1/oracle/segment/00001/k.json", 1000, 1000 * HOUR, now)
    settings = Settings(redis_url="redis://127.0.0.1:1/0", retention_jobs_max_age_h=1,
                        retention_cache_max_age_h=1).model_copy(update={"data_dir": root})
    summary = await run(settings)
    assert not summary["job_store_reachable"]
    assert (root / "jobs" / "maybe-running").exists()
    assert not (root / "cache" / "vision" / "s1").exists(), "cache entries go; emptied folders are pruned"
