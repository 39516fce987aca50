"""Safe extraction of uploaded scan archives."""

from __future__ import annotations

import io
import tarfile
import zipfile
from pathlib import Path

import pytest

from tab_scenes.archive import extract_archive
from tab_scenes.errors import SceneReadError

LIMITS = {"max_bytes": 10_000, "max_members": 10}


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def _tar(path: Path, build: list[tarfile.TarInfo], data: dict[str, bytes] | None = None) -> Path:
    with tarfile.open(path, "w:gz") as tf:
        for info in build:
            payload = (data or {}).get(info.name)
            if payload is not None:
                info.size = len(payload)
            tf.addfile(info, io.BytesIO(payload) if payload is not None else None)
    return path


def _code(archive: Path, dest: Path, **limits: int) -> str:
    with pytest.raises(SceneReadError) as err:
        extract_archive(archive, dest, **(LIMITS | limits))
    assert not dest.exists()
    return err.value.code


def test_good_zip_and_tar_extract(tmp_path: Path) -> None:
    z = _zip(tmp_path / "a.zip", {"scan/00000.txt": b"1 0 0 0", "scan/sub/x.png": b"png"})
    out = extract_archive(z, tmp_path / "z", **LIMITS)
    assert (out / "scan" / "sub" / "x.png").read_bytes() == b"png"
    t = _tar(tmp_path / "a.tgz", [tarfile.TarInfo("scan/a.txt")], {"scan/a.txt": b"abc"})
    assert (extract_archive(t, tmp_path / "t", **LIMITS) / "scan" / "a.txt").read_bytes() == b"abc"


def test_dotdot_and_absolute_members_are_unsafe(tmp_path: Path) -> None:
    assert _code(_zip(tmp_path / "a.zip", {"../evil.txt": b"x"}), tmp_path / "o1") == "archive_unsafe"
    assert _code(_zip(tmp_path / "b.zip", {"/etc/evil": b"x"}), tmp_path / "o2") == "archive_unsafe"
    tar = _tar(tmp_path / "c.tgz", [tarfile.TarInfo("ok/../../evil")], {"ok/../../evil": b"x"})
    assert _code(tar, tmp_path / "o3") == "archive_unsafe"
    assert not (tmp_path / "evil").exists() and not (tmp_path / "evil.txt").exists()


def test_links_and_devices_are_unsafe(tmp_path: Path) -> None:
    sym = tarfile.TarInfo("scan/link")
    sym.type, sym.linkname = tarfile.SYMTYPE, "/etc/passwd"
    assert _code(_tar(tmp_path / "s.tar", [sym]), tmp_path / "o1") == "archive_unsafe"
    hard = tarfile.TarInfo("scan/hard")
    hard.type, hard.linkname = tarfile.LNKTYPE, "etc/passwd"
    assert _code(_tar(tmp_path / "h.tar", [hard]), tmp_path / "o2") == "archive_unsafe"
    dev = tarfile.TarInfo("scan/dev")
    dev.type = tarfile.CHRTYPE
    assert _code(_tar(tmp_path / "d.tar", [dev]), tmp_path / "o3") == "archive_unsafe"
    info = zipfile.ZipInfo("scan/zlink")
    info.external_attr = (0o120777 << 16)
    with zipfile.ZipFile(tmp_path / "l.zip", "w") as zf:
        zf.writestr(info, "/etc/passwd")
    assert _code(tmp_path / "l.zip", tmp_path / "o4") == "archive_unsafe"


def test_size_and_member_limits(tmp_path: Path) -> None:
    big = _zip(tmp_path / "big.zip", {"a.bin": b"\0" * 20_000})
    assert _code(big, tmp_path / "o1") == "archive_too_large"
    many = _zip(tmp_path / "many.zip", {f"f{i}.txt": b"x" for i in range(11)})
    assert _code(many, tmp_path / "o2") == "archive_too_large"


def test_not_an_archive(tmp_path: Path) -> None:
    (tmp_path / "x.zip").write_bytes(b"this is not an archive")
    assert _code(tmp_path / "x.zip", tmp_path / "o") == "archive_invalid"
