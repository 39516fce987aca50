"""Safe extraction of an uploaded scan archive (zip or tar, optionally compressed).

Before anything is written: at most `max_members` members and `max_bytes` uncompressed bytes by their declared
sizes. Tar members then go through tarfile's own "data" extraction filter (PEP 706: no escape from the folder,
no devices or FIFOs, no ownership or odd modes) and, stricter, no links at all: a scan is files. A tar member's
data is exactly its declared size, so the declared total bounds what is written. Zip has no such filter: every
zip member's path and type are checked here (no absolute paths, no '..', no links or special files), and the
bytes actually written are counted, so a lying header cannot exceed the limit.
"""

from __future__ import annotations

import shutil
import tarfile
import zipfile
from collections.abc import Iterator
from pathlib import Path, PurePosixPath
from typing import IO

from tab_scenes.errors import SceneReadError

_CHUNK = 1 << 20


def _safe_name(name: str) -> PurePosixPath:
    clean = name.replace("\\", "/")
    path = PurePosixPath(clean)
    if not clean or "\x00" in clean or path.is_absolute() or clean.startswith("~") or ":" in path.parts[0]:
        raise SceneReadError("archive_unsafe", f"archive member has an absolute or odd path: {name!r}",
                             {"member": name})
    if any(part == ".." for part in path.parts):
        raise SceneReadError("archive_unsafe", f"archive member escapes the folder: {name!r}", {"member": name})
    return PurePosixPath(*[p for p in path.parts if p not in ("", ".")])


def _zip_sizes(zf: zipfile.ZipFile) -> Iterator[int]:
    """Declared sizes of the zip's members, each checked for a safe path and type first."""
    for info in zf.infolist():
        mode = info.external_attr >> 16
        if mode and (mode & 0o170000) not in (0, 0o100000, 0o040000):
            raise SceneReadError("archive_unsafe", f"archive member is a link or special file: {info.filename!r}",
                                 {"member": info.filename})
        _safe_name(info.filename)
        yield info.file_size


def _tar_filter(member: tarfile.TarInfo, dest: str) -> tarfile.TarInfo:
    """tarfile's "data" filter, no links, and no mode from the archive (files get the data root's umask, so the
    other services' users can read them, as for a zip)."""
    if member.issym() or member.islnk():
        raise SceneReadError("archive_unsafe", f"archive member is a link: {member.name!r}", {"member": member.name})
    try:
        # mode=None skips the chmod (tarfile's documented filter convention; typeshed types the field as int)
        return tarfile.data_filter(member, dest).replace(mode=None, deep=False)  # type: ignore[arg-type]
    except tarfile.FilterError as exc:
        # raised as ours: tarfile itself would skip a refused member silently at the default errorlevel
        raise SceneReadError("archive_unsafe", f"archive member is unsafe: {member.name!r} ({exc})",
                             {"member": member.name}) from exc


def _check(sizes: Iterator[int], max_bytes: int, max_members: int) -> None:
    total = 0
    for count, size in enumerate(sizes, start=1):
        total += size
        if count > max_members:
            raise SceneReadError("archive_too_large", f"archive has more than {max_members} members",
                                 {"max_members": max_members})
        if total > max_bytes:
            raise SceneReadError("archive_too_large", f"archive expands to more than {max_bytes} bytes",
                                 {"max_bytes": max_bytes})


def _copy(src: IO[bytes], target: Path, budget: int) -> int:
    written = 0
    with target.open("wb") as out:
        while chunk := src.read(_CHUNK):
            written += len(chunk)
            if written > budget:
                raise SceneReadError("archive_too_large", "archive expands past its size limit",
                                     {"max_bytes": budget})
            out.write(chunk)
    return written


#: Below this expanded size the ratio check does not apply (small scans of flat synthetic images compress well).
RATIO_FLOOR_BYTES = 64 << 20


def expansion_budget(archive_bytes: int, *, max_bytes: int, max_ratio: float | None) -> int:
    """Most bytes the archive may expand to: `max_bytes`, and at most `max_ratio` times its own size.

    Scans are mostly JPEG/PNG, which do not compress further (ratio ~1-3); a zip bomb's ratio is in the
    hundreds or thousands and is refused while extracting, before it fills the disk.
    """
    if max_ratio is None:
        return max_bytes
    return min(max_bytes, max(RATIO_FLOOR_BYTES, int(archive_bytes * max_ratio)))


def extract_archive(
    archive: Path, dest: Path, *, max_bytes: int, max_members: int, max_ratio: float | None = None
) -> Path:
    """Extract `archive` into the new or empty folder `dest` and return `dest`.

    Raises `SceneReadError` with code archive_invalid (not a zip/tar or corrupt), archive_unsafe or
    archive_too_large (more than `max_bytes`, or than `max_ratio` times the archive's size, see
    `expansion_budget`); on error `dest` is removed again (hence it must not hold anything else).
    """
    if dest.exists() and any(dest.iterdir()):
        raise FileExistsError(f"extraction folder {dest} is not empty")
    dest.mkdir(parents=True, exist_ok=True)
    max_bytes = expansion_budget(archive.stat().st_size, max_bytes=max_bytes, max_ratio=max_ratio)
    budget = max_bytes
    try:
        if zipfile.is_zipfile(archive):
            with zipfile.ZipFile(archive) as zf:
                _check(_zip_sizes(zf), max_bytes, max_members)
                for info in zf.infolist():
                    target = dest / _safe_name(info.filename)
                    if info.is_dir():
                        target.mkdir(parents=True, exist_ok=True)
                        continue
                    target.parent.mkdir(parents=True, exist_ok=True)
                    with zf.open(info) as src:
                        budget -= _copy(src, target, budget)
        elif tarfile.is_tarfile(archive):
            with tarfile.open(archive) as tf:
                _check((info.size for info in tf.getmembers()), max_bytes, max_members)
                tf.extractall(dest, filter=_tar_filter)
        else:
            raise SceneReadError("archive_invalid", "upload is neither a zip nor a tar archive")
    except SceneReadError:
        shutil.rmtree(dest, ignore_errors=True)
        raise
    except (zipfile.BadZipFile, tarfile.TarError, OSError, EOFError, ValueError) as exc:
        shutil.rmtree(dest, ignore_errors=True)
        raise SceneReadError("archive_invalid", f"archive is corrupt: {exc}") from exc
    return dest


__all__ = ["RATIO_FLOOR_BYTES", "expansion_budget", "extract_archive"]
