"""Each service package imports only what its image installs: its own package and the shared packages its
Dockerfile copies in. Test doubles, benchmarks and simulators (`tab_sim`, `tab_eval`, `tests`) are never among
them, so a module that needs one belongs in sim/, evaluation/ or tests/."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SERVICES = sorted(p.parent for p in (REPO / "services").glob("*/Dockerfile"))
OURS = re.compile(r"^(tab_[a-z]+|tests)$")


def _installed(service: Path) -> set[str]:
    """Our packages the image installs: every COPY of a package folder (shared/<x> or the service itself)."""
    copied = re.findall(r"^COPY (\S+) ", (service / "Dockerfile").read_text(), flags=re.MULTILINE)
    return {pkg.name for src in copied for pkg in (REPO / src).glob("tab_*") if pkg.is_dir()}


def _our_imports(package: Path) -> dict[str, set[str]]:
    """Top-level names of our packages each module imports anywhere (function-level imports included)."""
    found: dict[str, set[str]] = {}
    for path in package.rglob("*.py"):
        roots = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                roots |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                roots.add(node.module.split(".")[0])
        found[str(path.relative_to(REPO))] = {r for r in roots if OURS.match(r)}
    return found


@pytest.mark.parametrize("service", SERVICES, ids=lambda p: p.name)
def test_a_service_imports_only_what_its_image_installs(service: Path) -> None:
    installed = _installed(service)
    assert any(name not in {"tab_schemas", "tab_common", "tab_scenes"} for name in installed), installed
    (package,) = [p for p in service.glob("tab_*") if p.is_dir()]
    strays = {module: sorted(roots - installed) for module, roots in _our_imports(package).items() if roots - installed}
    assert strays == {}, f"{service.name} image installs {sorted(installed)}"
