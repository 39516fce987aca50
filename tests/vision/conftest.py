"""Vision test fixtures: the mini scene, tiny checkpoints in the published repositories' layouts, apps."""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from contextlib import AbstractAsyncContextManager, asynccontextmanager
from pathlib import Path

import httpx
import pytest

from tab_sim.checkpoints import save_vision_checkpoints
from tab_sim.mini_scene import build_mini_scene
from tab_vision.backends.registry import BackendRegistry
from tab_vision.config import Settings
from tab_vision.main import create_app

AppFactory = Callable[..., AbstractAsyncContextManager[httpx.AsyncClient]]


@pytest.fixture(scope="session")
def mini_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A data root holding the registered mini scene (shared: tests write only under cache/)."""
    root = tmp_path_factory.mktemp("vision-data")
    build_mini_scene(root)
    return root


@pytest.fixture(scope="session")
def tiny_dirs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The folder serving each backend, laid out as its hub repository: sam3 and sam3_tracker share one."""
    return save_vision_checkpoints(tmp_path_factory.mktemp("tiny-models"))


@pytest.fixture(scope="session")
def tiny_settings(tiny_dirs: dict[str, Path], mini_root: Path) -> Settings:
    return Settings(
        TAB_DATA_DIR=mini_root, backends=["sam3", "sam3_tracker", "sam", "groundingdino", "oracle"],
        sam3_model=str(tiny_dirs["sam3"]), sam3_tracker_model=str(tiny_dirs["sam3_tracker"]),
        sam_model=str(tiny_dirs["sam"]), groundingdino_model=str(tiny_dirs["groundingdino"]),
        local_files_only=True, device="cpu", batch_size=2, default_segment="oracle",
        default_points="oracle", default_detect="oracle",
    )


@pytest.fixture(scope="session")
def tiny_registry(tiny_settings: Settings) -> BackendRegistry:
    """Every backend loaded once through the production loader (BackendRegistry.load)."""
    registry = BackendRegistry(tiny_settings)
    registry.load()
    return registry


@pytest.fixture
def make_client() -> AppFactory:
    """`async with make_client(settings, registry=None) as client:` an in-process app with its lifespan run."""

    @asynccontextmanager
    async def factory(settings: Settings, registry: BackendRegistry | None = None) -> AsyncIterator[httpx.AsyncClient]:
        app = create_app(settings, registry=registry)
        async with app.router.lifespan_context(app):
            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://vision") as client:
                yield client

    return factory
