"""Fixtures of the geometry tests: an analytic scene, the real scan registered in a temporary data root."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tab_eval.real_scan import SCENE as REAL_SCENE
from tab_eval.real_scan import register_in_place
from tab_geometry.config import Settings
from tab_geometry.main import create_app
from tab_geometry.service import GeometryService
from tests.geometry.scenes import write_scene
from tests.utils.grants import grant_headers


@pytest.fixture(scope="session")
def analytic_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("geometry-analytic")
    write_scene(root)
    return root


@pytest.fixture(scope="session")
def client(analytic_root: Path) -> Iterator[TestClient]:
    """The geometry app over HTTP (in-process), on the analytic data root."""
    app = create_app(Settings(TAB_DATA_DIR=analytic_root))
    with TestClient(app, headers=grant_headers(analytic_root, "http")) as c:
        yield c


@pytest.fixture(scope="session")
def real_root(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data root whose `shared/` links to ../shared/data, with the real scan registered (frames read in place)."""
    root = tmp_path_factory.mktemp("geometry-real")
    register_in_place(root, shared_data, REAL_SCENE)
    return root


@pytest.fixture(scope="session")
def real_service(real_root: Path) -> GeometryService:
    return GeometryService(real_root)
