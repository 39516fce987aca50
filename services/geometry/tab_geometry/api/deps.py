"""Injectable dependencies of the geometry routers."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from tab_geometry.service import GeometryService


def get_geometry(request: Request) -> GeometryService:
    return request.app.state.geometry


GeometryDep = Annotated[GeometryService, Depends(get_geometry)]
