"""A private dev stack (scripts/devstack.py's `DevStack`) for the ablation, the bench and the end-to-end test.

Each stack runs on free ports with its own state and log folder (`<data_root>/../stack/run-*/`), so it never
collides with a `make up` stack or another private one; the simulators' latency or imperfection settings are
passed as environment variables.
"""

from __future__ import annotations

import importlib.util
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[2]
DEVSTACK = REPO / "scripts" / "devstack.py"


class StackUnavailable(RuntimeError):
    """scripts/devstack.py is not in this checkout."""


def devstack_module() -> ModuleType:
    """scripts/devstack.py, loaded by path (scripts/ is not a package): the one way the demo, the evaluation and
    the tests reach it, whatever the current directory and `sys.path`."""
    if not DEVSTACK.is_file():
        raise StackUnavailable(f"{DEVSTACK} not found")
    if "tab_devstack" in sys.modules:
        return sys.modules["tab_devstack"]
    spec = importlib.util.spec_from_file_location("tab_devstack", DEVSTACK)
    if spec is None or spec.loader is None:
        raise StackUnavailable(f"cannot load {DEVSTACK}")
    module = importlib.util.module_from_spec(spec)
    sys.modules["tab_devstack"] = module
    spec.loader.exec_module(module)
    return module


@contextmanager
def dev_stack(data_root: Path, env: dict[str, str], run_dir: Path | None = None,
              urls: dict[str, str] | None = None) -> Iterator[str]:
    """Start every service on free ports with `env` added, yield the agent's base URL, stop them all after.
    `urls`, if given, receives every service's base URL by name (the bench resets the simulated VLM's cache)."""
    mod = devstack_module()
    ports = {name: mod.free_port() for name in mod.DEFAULT_PORTS}
    base = data_root.parent / "stack"
    base.mkdir(parents=True, exist_ok=True)
    # one folder per stack: DevStack stops the pids of its state file, which two stacks must never share
    root = run_dir or Path(tempfile.mkdtemp(prefix="run-", dir=base))
    root.mkdir(parents=True, exist_ok=True)
    stack = mod.DevStack(root=root, data_dir=data_root, ports=ports, extra_env=dict(env))
    stack.start()
    if urls is not None:
        urls.update({name: str(url) for name, url in stack.urls.items()})
    try:
        yield str(stack.urls["agent"])
    finally:
        stack.stop()


__all__ = ["StackUnavailable", "dev_stack", "devstack_module"]
