"""Create and rotate the deployment's secrets: the service token and the agent's API keys file.

Compose mounts the files of this folder as secrets (`docker-compose.yml`, `${TAB_SECRETS_DIR:-./secrets}`);
Kubernetes reads the same files into the Secret `tab-secrets` (`kubectl create secret generic tab-secrets
--from-file=secrets/`, see docs/security.md). Files:

    service_token    the service-to-service token(s), one per line: the first is sent, every line is accepted
    api_keys.json    `{"keys": [{tenant, sha256, name}], "tenants": {}}` (tab_common.auth.ApiKeyFile)

Commands (a new API key goes to stdout, alone on its line, exactly once; everything else to stderr):

    python deploy/credentials.py init [--tenant default]   a random token and a first key for the tenant
    python deploy/credentials.py key add TENANT [--name ci] another key (only its SHA-256 is stored)
    python deploy/credentials.py key revoke NAME_OR_SHA256  remove keys by name or digest
    python deploy/credentials.py key list                   tenants, names and digest prefixes (never a key)
    python deploy/credentials.py token add|promote|retire   rotate the service token in three steps

Files are rewritten in place, never replaced by a rename: Compose bind-mounts each file, and a bind mount keeps
showing the old inode after a rename, so running containers would never see the change. The services re-read
a file when its mtime or size changes, so every step takes effect without a restart.
"""

from __future__ import annotations

import argparse
import os
import secrets
import sys
from pathlib import Path

from tab_common.auth import ApiKeyFile, ApiKeyRecord, hash_key, new_api_key

REPO = Path(__file__).resolve().parents[1]
TOKEN_FILE = "service_token"
KEYS_FILE = "api_keys.json"
DEFAULT_TENANT = "default"


def default_dir() -> Path:
    """`TAB_SECRETS_DIR` (relative to the checkout, as Compose resolves it) or `./secrets`."""
    return REPO / os.environ.get("TAB_SECRETS_DIR", "secrets")


def write_in_place(path: Path, text: str) -> None:
    """Overwrite `path`'s content keeping its inode (see the module docstring), or create it.

    The new text is written over the old and the rest cut off after, so a reader never sees an empty file. The
    services notice a change by mtime and size: a rewrite of the same size within one clock tick would keep
    both, so the mtime is moved past the old one. Mode 0644 inside the 0700 folder: the containers run as uid
    10001 and Compose cannot change the owner of a file secret, while the folder keeps every other user out.
    """
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        before = os.fstat(fd).st_mtime_ns
        data = text.encode()
        os.pwrite(fd, data, 0)
        os.ftruncate(fd, len(data))
        after = os.fstat(fd)
        if after.st_mtime_ns <= before:
            os.utime(fd, ns=(after.st_atime_ns, before + 1_000_000))
        os.fsync(fd)
    finally:
        os.close(fd)


def read_tokens(folder: Path) -> list[str]:
    return [line.strip() for line in (folder / TOKEN_FILE).read_text().splitlines() if line.strip()]


def write_tokens(folder: Path, tokens: list[str]) -> None:
    write_in_place(folder / TOKEN_FILE, "".join(f"{t}\n" for t in tokens))


def read_keys(folder: Path) -> ApiKeyFile:
    return ApiKeyFile.model_validate_json((folder / KEYS_FILE).read_text())


def write_keys(folder: Path, keys: ApiKeyFile) -> None:
    write_in_place(folder / KEYS_FILE, keys.model_dump_json(indent=2, exclude_none=True) + "\n")


def new_token() -> str:
    return secrets.token_urlsafe(32)


def init(folder: Path, tenant: str = DEFAULT_TENANT, name: str | None = "first key") -> str:
    """Create the folder, a random service token and a keys file with one key for `tenant`; return that key.

    Refuses when either file exists: overwriting a deployment's secrets would lock every client out.
    """
    existing = [f for f in (TOKEN_FILE, KEYS_FILE) if (folder / f).exists()]
    if existing:
        raise SystemExit(f"{folder}: {', '.join(existing)} exists already; rotate with `token` and `key`")
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    folder.chmod(0o700)
    write_tokens(folder, [new_token()])
    write_keys(folder, ApiKeyFile())
    return add_key(folder, tenant, name)


def add_key(folder: Path, tenant: str, name: str | None = None) -> str:
    keys = read_keys(folder)
    key = new_api_key()
    keys.keys.append(ApiKeyRecord(tenant=tenant, sha256=hash_key(key), name=name))
    write_keys(folder, keys)
    return key


def revoke_key(folder: Path, which: str) -> int:
    """Remove every key whose name or SHA-256 is `which`; the count removed."""
    keys = read_keys(folder)
    kept = [k for k in keys.keys if which not in (k.name, k.sha256)]
    removed = len(keys.keys) - len(kept)
    if removed:
        write_keys(folder, keys.model_copy(update={"keys": kept}))
    return removed


def rotate_token(folder: Path, step: str) -> list[str]:
    """One step of a token rotation; the tokens after it (first: the one clients send).

    `add`: a new token, accepted but not yet sent. `promote`: the newest token becomes the one sent.
    `retire`: only the token sent stays. On Kubernetes wait between steps until every pod sees the file.
    """
    tokens = read_tokens(folder)
    if not tokens:
        raise SystemExit(f"{folder / TOKEN_FILE} holds no token: run `init` on a fresh folder")
    if step == "add":
        tokens = [*tokens, new_token()]
    elif step == "promote":
        if len(tokens) < 2:
            raise SystemExit("only one token: `token add` first")
        tokens = [tokens[-1], *tokens[:-1]]
    else:
        tokens = tokens[:1]
    write_tokens(folder, tokens)
    return tokens


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dir", type=Path, default=None, help="the secrets folder (default: $TAB_SECRETS_DIR or "
                        "./secrets of the checkout)")
    commands = parser.add_subparsers(dest="command", required=True)
    first = commands.add_parser("init", help="a new folder with a token and a first API key")
    first.add_argument("--tenant", default=DEFAULT_TENANT)
    key = commands.add_parser("key", help="add, revoke or list API keys")
    key_action = key.add_subparsers(dest="action", required=True)
    add = key_action.add_parser("add")
    add.add_argument("tenant")
    add.add_argument("--name", default=None, help="a label: which client, when issued")
    revoke = key_action.add_parser("revoke")
    revoke.add_argument("which", help="a key's name or SHA-256")
    key_action.add_parser("list")
    token = commands.add_parser("token", help="rotate the service token: add, then promote, then retire")
    token.add_argument("step", choices=["add", "promote", "retire"])
    args = parser.parse_args(argv)
    folder: Path = args.dir or default_dir()

    def say(message: str) -> None:
        sys.stderr.write(message + "\n")

    if args.command == "init":
        new = init(folder, args.tenant)
        say(f"created {folder / TOKEN_FILE} and {folder / KEYS_FILE}; API key for tenant {args.tenant!r} "
            "(shown once, only its SHA-256 is stored):")
        sys.stdout.write(new + "\n")
    elif args.command == "key" and args.action == "add":
        new = add_key(folder, args.tenant, args.name)
        say(f"added a key for tenant {args.tenant!r} to {folder / KEYS_FILE} (shown once):")
        sys.stdout.write(new + "\n")
    elif args.command == "key" and args.action == "revoke":
        removed = revoke_key(folder, args.which)
        say(f"revoked {removed} key(s)")
        return 0 if removed else 1
    elif args.command == "key":
        for record in read_keys(folder).keys:
            sys.stdout.write(f"{record.tenant}\t{record.name or '-'}\t{record.sha256[:12]}...\n")
    else:
        tokens = rotate_token(folder, args.step)
        say(f"{folder / TOKEN_FILE}: {len(tokens)} token(s) accepted, the first is sent")
    return 0


if __name__ == "__main__":
    sys.exit(main())
