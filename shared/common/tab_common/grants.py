"""Write grants: a tool service writes a caller-named output only inside the job folder the agent granted.

The agent's worker sends, with every tool call of job J, the header `X-Write-Grant: J.<HMAC>`; the HMAC is
keyed with the service token (or, in open mode, with a random key kept on the shared data root, which no API
serves). A tool service accepts an `out` reference only under `jobs/J/`, with the expected suffix, never onto a
folder and never through a symlink. Without a valid grant an explicit `out` is refused (403), so neither the
scene registry nor another job's artifacts can be overwritten through a tool service.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import secrets
from pathlib import Path

from fastapi import Request

from tab_common.artifacts import job_ref, resolve_ref
from tab_common.auth import ServiceTokens
from tab_common.errors import InvalidInput, ServiceError

GRANT_HEADER = "X-Write-Grant"
GRANT_KEY_FILE = "registry/.write-grant.key"
_JOB_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


class WriteNotGranted(ServiceError):
    status_code = 403
    code = "write_not_granted"


def _file_key(data_root: Path) -> bytes:
    """The open-mode key: created once (atomically, first writer wins) on the data root every service shares."""
    path = data_root / GRANT_KEY_FILE
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{secrets.token_hex(8)}.tmp")
        tmp.write_text(secrets.token_hex(32))
        tmp.chmod(0o600)
        try:
            os.link(tmp, path)
        except FileExistsError:
            pass
        finally:
            tmp.unlink(missing_ok=True)
    return path.read_bytes().strip()


def grant_keys(data_root: Path, tokens: ServiceTokens) -> list[bytes]:
    """Signing keys, the first used to issue: one per accepted service token (rotation), else the data-root key."""
    keys = [hashlib.sha256(b"tab-write-grant:" + t.encode()).digest() for t in tokens.tokens()]
    return keys or [_file_key(data_root)]


def issue_grant(key: bytes, job_id: str) -> str:
    """The header value granting writes under `jobs/<job_id>/`."""
    return f"{job_id}.{hmac.new(key, job_id.encode(), hashlib.sha256).hexdigest()}"


def granted_job(keys: list[bytes], grant: str | None) -> str | None:
    """The job id a grant is valid for, or None when it is absent or forged."""
    if not grant:
        return None
    job_id, _, _ = grant.rpartition(".")
    if not _JOB_ID.match(job_id):
        return None
    return job_id if any(hmac.compare_digest(grant, issue_grant(k, job_id)) for k in keys) else None


def check_output(data_root: Path, ref: str, job_id: str | None, *, suffixes: tuple[str, ...]) -> Path:
    """Resolve output `ref` if the caller may write it: under its granted job folder, a file with a known suffix."""
    if job_id is None:
        raise WriteNotGranted(f"writing {ref!r} needs the {GRANT_HEADER} the agent issues for a job",
                              details={"ref": ref})
    folder = job_ref(job_id)
    if not ref.startswith(folder):
        raise WriteNotGranted(f"this call may write only under {folder}", details={"ref": ref, "allowed": folder})
    path = resolve_ref(data_root, ref, must_exist=False)
    if not path.name.lower().endswith(suffixes):
        raise InvalidInput(f"output must end with {' or '.join(suffixes)}", code="invalid_artifact_ref",
                           details={"ref": ref})
    if (data_root / folder).resolve() not in path.parents:
        raise WriteNotGranted("output resolves outside the granted job folder", details={"ref": ref})
    if path.is_dir():
        raise InvalidInput("output names an existing folder", code="invalid_artifact_ref", details={"ref": ref})
    return path


def check_request_output(request: Request, ref: str, *, suffixes: tuple[str, ...]) -> Path:
    """`check_output` for the job that the request's `X-Write-Grant` header is valid for."""
    data_root = Path(request.app.state.settings.data_dir)
    keys = grant_keys(data_root, request.app.state.service_tokens)
    return check_output(data_root, ref, granted_job(keys, request.headers.get(GRANT_HEADER)), suffixes=suffixes)

__all__ = [
    "GRANT_HEADER",
    "WriteNotGranted",
    "check_output",
    "check_request_output",
    "grant_keys",
    "granted_job",
    "issue_grant",
]
