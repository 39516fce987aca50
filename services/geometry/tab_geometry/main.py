"""Assemble the geometry service's app: the serving object is built once in the lifespan."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI

from tab_common.app import build_app
from tab_geometry import __version__
from tab_geometry.api.routes import bbox, centroid_complete, project, reconstruct
from tab_geometry.config import Settings
from tab_geometry.service import GeometryService

SERVICE = "geometry"


def create_app(settings: Settings | None = None) -> FastAPI:
    """The geometry app for `settings` (read from the environment when None)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.geometry = GeometryService(
            settings.data_dir, settings.depth_cache_frames, settings.camera_cache_scenes, settings.io_threads
        )
        yield
        app.state.geometry.close()

    return build_app(
        service=SERVICE,
        version=__version__,
        routers=[reconstruct.router, centroid_complete.router, bbox.router, project.router],
        lifespan=lifespan,
        settings=settings,
    )
