"""Retention of the shared data root: which job folders and vision cache entries to delete, oldest first.

Pure file-system logic with no service behind it: the caller says which job ids are still live (queued or
running, from the job store), and those folders are never touched, whatever their age or the size budget.
Units are whole job folders (`jobs/<id>/`) and whole cache leaf folders (`cache/vision/<scene>/<backend>/
<kind>/<frame>/`, or a scene's `marks/`), so a cache entry never loses its masks while its JSON stays. A unit's
age is that of its newest file: nothing younger than `min_age_s` is deleted, which also covers a job that
became live after the caller read the live set, and cache entries a running job has just written.

Symlinks are neither followed nor deleted: the data root may hold links that point at data kept elsewhere.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from tab_common.artifacts import JOBS_DIR

Kind = Literal["job", "cache"]
VISION_CACHE_DIR = "cache/vision"


@dataclass(frozen=True)
class Unit:
    """One deletable folder: a job's or a cache leaf's."""

    kind: Kind
    path: Path
    #: Job id for a job folder; the path relative to the data root for a cache leaf.
    key: str
    newest_mtime: float
    size_bytes: int


@dataclass(frozen=True)
class Budget:
    """Limits of one kind of unit: delete what is older than `max_age_s`, then oldest first down to `max_bytes`."""

    max_age_s: float | None
    max_bytes: int | None


@dataclass(frozen=True)
class Policy:
    jobs: Budget
    cache: Budget
    #: Never delete a unit with a file written this recently (must exceed the longest job run).
    min_age_s: float = 3600.0


def _tree_stats(folder: Path) -> tuple[float, int]:
    """(newest mtime, total bytes) of the regular files under `folder`, symlinks not followed."""
    newest, total = 0.0, 0
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=False):
        dirnames[:] = [d for d in dirnames if not os.path.islink(os.path.join(dirpath, d))]
        for name in filenames:
            try:
                st = os.lstat(os.path.join(dirpath, name))
            except FileNotFoundError:
                continue
            if not os.path.islink(os.path.join(dirpath, name)):
                newest, total = max(newest, st.st_mtime), total + st.st_size
    if newest == 0.0:
        newest = os.lstat(folder).st_mtime
    return newest, total


def scan(data_root: Path) -> list[Unit]:
    """Every job folder and every vision cache leaf folder under `data_root`."""
    units: list[Unit] = []
    jobs = data_root / JOBS_DIR
    if jobs.is_dir():
        for entry in os.scandir(jobs):
            if entry.is_dir(follow_symlinks=False):
                newest, size = _tree_stats(Path(entry.path))
                units.append(Unit("job", Path(entry.path), entry.name, newest, size))
    cache = data_root / VISION_CACHE_DIR
    if cache.is_dir():
        for dirpath, dirnames, filenames in os.walk(cache, followlinks=False):
            dirnames[:] = [d for d in dirnames if not os.path.islink(os.path.join(dirpath, d))]
            if filenames and not dirnames:
                folder = Path(dirpath)
                newest, size = _tree_stats(folder)
                units.append(Unit("cache", folder, folder.relative_to(data_root).as_posix(), newest, size))
    return units


def plan(units: Iterable[Unit], policy: Policy, live_jobs: set[str], now: float | None = None) -> list[Unit]:
    """The units to delete, oldest first; live jobs and anything younger than `min_age_s` are kept."""
    now = time.time() if now is None else now
    doomed: list[Unit] = []
    for kind, budget in (("job", policy.jobs), ("cache", policy.cache)):
        mine = sorted((u for u in units if u.kind == kind), key=lambda u: u.newest_mtime)
        keep = [u for u in mine if (kind == "job" and u.key in live_jobs) or now - u.newest_mtime < policy.min_age_s]
        kept = {u.path for u in keep}
        candidates = [u for u in mine if u.path not in kept]
        if budget.max_age_s is not None:
            old = [u for u in candidates if now - u.newest_mtime > budget.max_age_s]
            doomed += old
            candidates = [u for u in candidates if u not in old]
        if budget.max_bytes is not None:
            total = sum(u.size_bytes for u in keep) + sum(u.size_bytes for u in candidates)
            for unit in candidates:
                if total <= budget.max_bytes:
                    break
                doomed.append(unit)
                total -= unit.size_bytes
    return sorted(doomed, key=lambda u: u.newest_mtime)


def delete(data_root: Path, units: Iterable[Unit]) -> int:
    """Remove the planned folders (one already gone is fine) and the cache folders they leave empty.

    Returns the bytes freed.
    """
    freed = 0
    stop = {data_root / JOBS_DIR, data_root / VISION_CACHE_DIR}
    for unit in units:
        if unit.path.is_symlink():
            continue
        shutil.rmtree(unit.path, ignore_errors=True)
        if unit.path.exists():
            continue
        freed += unit.size_bytes
        parent = unit.path.parent
        while parent not in stop and data_root in parent.parents:
            try:
                parent.rmdir()
            except OSError:
                break
            parent = parent.parent
    return freed


__all__ = ["Budget", "Policy", "Unit", "delete", "plan", "scan"]
