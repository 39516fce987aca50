"""Files a job wrote under `jobs/<job_id>/`, listed and resolved without ever leaving that folder."""

from __future__ import annotations

from pathlib import Path

from tab_common.artifacts import job_ref, resolve_ref
from tab_common.errors import NotFound
from tab_schemas.agent import JobArtifact


def job_dir(data_root: Path, job_id: str) -> Path:
    return data_root / job_ref(job_id)


def list_artifacts(data_root: Path, job_id: str) -> list[JobArtifact]:
    folder = job_dir(data_root, job_id)
    if not folder.is_dir():
        return []
    root = folder.resolve()
    return [
        JobArtifact(name=p.relative_to(folder).as_posix(), size_bytes=p.stat().st_size)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not p.name.startswith(".") and root in p.resolve().parents
    ]


def artifact_path(data_root: Path, job_id: str, name: str) -> Path:
    """The file `name` of the job; refuses '..', absolute names and symlinks out of the job folder."""
    path = resolve_ref(data_root, job_ref(job_id, name), must_exist=False)
    if job_dir(data_root, job_id).resolve() not in path.parents or not path.is_file():
        raise NotFound(f"artifact not found: {name}", code="artifact_not_found", details={"name": name})
    return path


__all__ = ["artifact_path", "job_dir", "list_artifacts"]
