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
    return {pkg.name for src in copied for pkg in (REPO / src).glob("tab_*") if _is_package(pkg)}


def _is_package(path: Path) -> bool:
    """A package folder, not the `tab_x.egg-info` an editable install leaves beside it."""
    return path.is_dir() and (path / "__init__.py").is_file()


def _imports(path: Path) -> set[str]:
    """Every module `path` imports by absolute name, anywhere in it (function-level imports included)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _our_imports(package: Path) -> dict[str, set[str]]:
    """Top-level names of our packages each module of `package` imports."""
    return {str(path.relative_to(REPO)): {n.split(".")[0] for n in _imports(path) if OURS.match(n.split(".")[0])}
            for path in package.rglob("*.py")}


@pytest.mark.parametrize("service", SERVICES, ids=lambda p: p.name)
def test_a_service_imports_only_what_its_image_installs(service: Path) -> None:
    installed = _installed(service)
    assert any(name not in {"tab_schemas", "tab_common", "tab_scenes"} for name in installed), installed
    (package,) = [p for p in service.glob("tab_*") if _is_package(p)]
    strays = {module: sorted(roots - installed) for module, roots in _our_imports(package).items() if roots - installed}
    assert strays == {}, f"{service.name} image installs {sorted(installed)}"


#: Inside the agent, which layer may not import which: the API and the jobs layer never the worker or the
#: pipeline; the clients never the pipeline (the pipeline uses them, not the other way round).
AGENT_FORBIDDEN = {
    "api": {"worker", "pipeline"},
    "jobs": {"worker", "pipeline", "api", "clients"},
    "clients": {"pipeline", "worker", "api", "jobs"},
    "pipeline": {"worker", "api", "jobs"},
}


@pytest.mark.parametrize("layer", sorted(AGENT_FORBIDDEN))
def test_agent_layers_do_not_reach_across(layer: str) -> None:
    package = REPO / "services" / "agent" / "tab_agent" / layer
    reached = {}
    for path in package.rglob("*.py"):
        bad = sorted(n for n in _imports(path) if n.split(".")[:1] == ["tab_agent"]
                     and n.split(".")[1:2] and n.split(".")[1] in AGENT_FORBIDDEN[layer])
        if bad:
            reached[str(path.relative_to(package))] = bad
    assert reached == {}
