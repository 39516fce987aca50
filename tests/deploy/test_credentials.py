"""deploy/credentials.py (`make secrets`): the files it writes are what the services read, a rotation step is
seen without a restart, and rewriting keeps the inode (a Compose bind mount would miss a renamed file)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from tab_common.auth import ApiKeyRing, ServiceTokens, Unauthorized

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "deploy" / "credentials.py"


def _load() -> ModuleType:
    spec = importlib.util.spec_from_file_location("deploy_credentials", SCRIPT)
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


credentials = _load()


def _ring(folder: Path) -> ApiKeyRing:
    return ApiKeyRing(None, folder / "api_keys.json", default_jobs=10, default_storage_mb=100)


def test_init_prints_only_the_key_and_writes_files_the_services_accept(tmp_path: Path) -> None:
    folder = tmp_path / "secrets"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--dir", str(folder), "init"], capture_output=True,
                          text=True, timeout=60, check=True)
    key = proc.stdout.strip()
    assert key.startswith("tab_") and "\n" not in key and key not in proc.stderr
    assert folder.stat().st_mode & 0o777 == 0o700
    assert key not in (folder / "api_keys.json").read_text(), "the key itself must never be stored"
    assert _ring(folder).authenticate(key).id == "default"
    with pytest.raises(Unauthorized):
        _ring(folder).authenticate("tab_" + "x" * 43)
    tokens = ServiceTokens(path=folder / "service_token")
    (token,) = tokens.tokens()
    assert len(token) >= 43 and tokens.accepts(token)
    again = subprocess.run([sys.executable, str(SCRIPT), "--dir", str(folder), "init"], capture_output=True,
                           text=True, timeout=60)
    assert again.returncode != 0 and "exists already" in again.stderr
    assert _ring(folder).authenticate(key).id == "default", "a second init must not replace the secrets"


def test_keys_are_added_and_revoked_in_place_and_seen_without_reload(tmp_path: Path) -> None:
    folder = tmp_path / "secrets"
    first = credentials.init(folder)
    ring = _ring(folder)
    inode = (folder / "api_keys.json").stat().st_ino
    second = credentials.add_key(folder, "acme", "ci")
    assert ring.authenticate(second).id == "acme" and ring.authenticate(first).id == "default"
    assert credentials.revoke_key(folder, "ci") == 1
    with pytest.raises(Unauthorized):
        ring.authenticate(second)
    assert ring.authenticate(first).id == "default"
    assert (folder / "api_keys.json").stat().st_ino == inode
    assert credentials.revoke_key(folder, "no such key") == 0


def test_token_rotation_steps_keep_every_reader_in_agreement(tmp_path: Path) -> None:
    """add: both accepted, old still sent; promote: new sent, old accepted; retire: only the new one."""
    folder = tmp_path / "secrets"
    credentials.init(folder)
    path = folder / "service_token"
    inode = path.stat().st_ino
    tool, agent = ServiceTokens(path=path), ServiceTokens(path=path)
    (old,) = tool.tokens()
    credentials.rotate_token(folder, "add")
    new = tool.tokens()[-1]
    assert new != old and agent.current() == old and tool.accepts(old) and tool.accepts(new)
    credentials.rotate_token(folder, "promote")
    assert agent.current() == new and tool.accepts(old)
    credentials.rotate_token(folder, "retire")
    assert tool.tokens() == [new] and not tool.accepts(old)
    assert path.stat().st_ino == inode
    with pytest.raises(SystemExit, match="add"):
        credentials.rotate_token(folder, "promote")


def test_shorter_content_leaves_no_stale_tail(tmp_path: Path) -> None:
    path = tmp_path / "f"
    credentials.write_in_place(path, "a much longer first content\n")
    credentials.write_in_place(path, "short\n")
    assert path.read_text() == "short\n"


def test_a_same_size_rewrite_always_moves_the_mtime(tmp_path: Path) -> None:
    """The services re-read on (mtime, size): two same-size writes within one clock tick must still differ."""
    path = tmp_path / "f"
    stamps = []
    for text in ("aaaa\n", "bbbb\n", "cccc\n"):
        credentials.write_in_place(path, text)
        stamps.append(path.stat().st_mtime_ns)
    assert stamps[0] < stamps[1] < stamps[2]
