"""Routes from their declarations: a router serves a `tab_schemas.endpoints.Endpoint` with the declared path,
method and response model, so the router cannot drift from what the agent's client sends and parses."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import APIRouter
from pydantic import BaseModel

from tab_schemas.endpoints import Endpoint

F = TypeVar("F", bound=Callable[..., Any])


def declared_route(router: APIRouter, endpoint: Endpoint[Any, BaseModel], **options: Any) -> Callable[[F], F]:
    """`router`'s decorator for `endpoint` (the router has no prefix: the declared path is the full path)."""
    return router.api_route(endpoint.path, methods=[endpoint.method], response_model=endpoint.response, **options)


__all__ = ["declared_route"]
