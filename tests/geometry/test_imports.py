"""The geometry maths stays free of web frameworks; only the app and router modules import one."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import tab_geometry

PACKAGE = Path(tab_geometry.__file__).parent
WEB = {"fastapi", "starlette", "uvicorn", "httpx"}
WEB_ALLOWED = {"main.py", "__main__.py"}
PURE = ["camera", "scene_geometry", "fusion", "cleaning", "visibility", "boxes", "ply", "depth_cache"]


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def test_only_router_and_app_modules_import_a_web_framework() -> None:
    offenders = [
        str(p.relative_to(PACKAGE))
        for p in PACKAGE.rglob("*.py")
        if "api" not in p.relative_to(PACKAGE).parts and p.name not in WEB_ALLOWED and _imported_roots(p) & WEB
    ]
    assert offenders == []


def test_pure_modules_do_not_pull_a_web_framework_in_transitively() -> None:
    code = (
        "import sys\n"
        + "".join(f"import tab_geometry.{m}\n" for m in PURE)
        + f"print(sorted(m for m in {sorted(WEB)!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
