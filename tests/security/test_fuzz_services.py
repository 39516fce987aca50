"""Property-based runs of the three tool services (schemathesis, in process): no 5xx, answers as documented.

Bounded for `make test` (a few examples per operation); `make chaos` runs the same with many more examples
(`TAB_FUZZ_EXAMPLES`). The agent's own run is tests/agent/api/test_schemathesis.py.
"""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
import schemathesis
from fastapi import FastAPI

from tab_geometry.config import Settings as GeometrySettings
from tab_geometry.main import create_app as geometry_app
from tab_sim.mini_scene import build_mini_scene
from tab_sim.vlm.app import create_app as sim_app
from tab_sim.vlm.config import SimVLMSettings
from tab_vision.config import Settings as VisionSettings
from tab_vision.main import create_app as vision_app
from tab_vlm.backends.openai import OpenAIBackend
from tab_vlm.config import Settings as VLMSettings
from tab_vlm.main import create_app as vlm_app
from tests.geometry.scenes import write_scene
from tests.utils.fuzz import fuzz_operations


def _app(service: str, root: Path) -> FastAPI:
    if service == "vision":
        return vision_app(VisionSettings(TAB_DATA_DIR=root, backends=["oracle"], warmup=False))
    if service == "geometry":
        return geometry_app(GeometrySettings(TAB_DATA_DIR=root))
    sim = sim_app(SimVLMSettings(data_dir=root))
    return vlm_app(VLMSettings(TAB_DATA_DIR=root, base_url="http://simvlm/v1", model="simulated-vlm"),
                   backend_factory=lambda s: OpenAIBackend(s, transport=httpx.ASGITransport(app=sim)))


@pytest.fixture(scope="module")
def fuzz_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fuzz-tools")
    build_mini_scene(root)
    write_scene(root)
    return root


@pytest.mark.parametrize("service", ["vision", "geometry", "vlm"])
def test_tool_service_never_5xx_and_conforms(service: str, fuzz_root: Path) -> None:
    """Every operation of the service's OpenAPI document; one failing case fails with its reproduction."""
    schema = schemathesis.openapi.from_asgi("/openapi.json", _app(service, fuzz_root)).exclude(
        path_regex=r"/readyz$")
    fuzz_operations(schema, min_operations=4, default_examples=6)
