"""Every docstring example (`>>>`) in our packages runs: a module with examples is found by its text, so a new
one is collected without being listed here."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Folders holding our importable packages (each `tab_*` folder below one of them is a package).
ROOTS = ["shared/schemas", "shared/common", "shared/scenes", "services/geometry", "services/vision",
         "services/vlm-proxy", "services/agent", "sim", "evaluation", "clients/python"]


def _modules_with_examples() -> list[str]:
    found = []
    for root in ROOTS:
        base = REPO / root
        for path in sorted(base.glob("tab_*/**/*.py")):
            if ">>> " in path.read_text(encoding="utf-8"):
                parts = path.relative_to(base).with_suffix("").parts
                found.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return found


MODULES = _modules_with_examples()


def test_the_examples_are_found() -> None:
    assert "tab_geometry.camera" in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_hold(name: str) -> None:
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(importlib.import_module(name), optionflags=flags, verbose=False)
    assert result.attempted > 0 and result.failed == 0, f"{result.failed} of {result.attempted} examples failed"
