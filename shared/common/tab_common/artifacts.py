"""Artifact references: paths relative to the data root, resolved without ever leaving it.

The schema type `ArtifactRef` already refuses '..' and absolute paths; `resolve_ref` adds the check that
needs the filesystem (a symlink inside the data root that points outside it).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from tab_common.errors import NotFound, ServiceError
from tab_schemas.common import _check_artifact_ref

#: Shared-data-root contract (docs/deployment.md): services may run as different uids that share one group,
#: so artifacts are group-readable and folders group-writable (a job's folder gets files from the agent,
#: vision and geometry); the setgid bit on the data root passes its group down to every new folder.
FILE_MODE = 0o640
DATA_UMASK = 0o007


class ArtifactEscape(ServiceError):
    status_code = 422
    code = "invalid_artifact_ref"

#: The data root's folder of per-job outputs, `jobs/<job_id>/`: the only place a tool call may write (grants).
JOBS_DIR = "jobs"


def job_ref(job_id: str, name: str = "") -> str:
    """Reference of job `job_id`'s folder (`jobs/<id>/`, with the slash) or of its file `name`: the one spelling of
    where a job's files live, for the agent, the grants and retention."""
    return f"{JOBS_DIR}/{job_id}/{name}"


def resolve_ref(data_root: Path, ref: str, *, must_exist: bool = True) -> Path:
    """Absolute path of `ref` under `data_root`; raises `ArtifactEscape` or `NotFound` (artifact_not_found)."""
    try:
        clean = _check_artifact_ref(ref)
    except ValueError as exc:
        raise ArtifactEscape(str(exc), details={"ref": ref}) from exc
    root = data_root.resolve()
    path = (root / clean).resolve()
    if path != root and root not in path.parents:
        raise ArtifactEscape("artifact reference resolves outside the data root", details={"ref": ref})
    if must_exist and not path.exists():
        raise NotFound(f"artifact not found: {ref}", code="artifact_not_found", details={"ref": ref})
    return path


def to_ref(data_root: Path, path: Path) -> str:
    """Reference of a path under the data root (the inverse of `resolve_ref`)."""
    return path.resolve().relative_to(data_root.resolve()).as_posix()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write via a temporary file and rename, so concurrent readers never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def apply_data_umask() -> None:
    """Folders this process creates become 0770 (setgid inherited); call once at process start."""
    os.umask(DATA_UMASK)


__all__ = ["DATA_UMASK", "FILE_MODE", "JOBS_DIR", "ArtifactEscape", "apply_data_umask", "atomic_write_bytes",
           "job_ref", "resolve_ref", "to_ref"]
