"""/v1/scenes: register (folder under the data root, or uploaded archive), list, inspect and remove scenes."""

from __future__ import annotations

import asyncio
import shutil
import tempfile
from pathlib import Path as FsPath
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from pydantic import TypeAdapter, ValidationError
from starlette.datastructures import UploadFile

from tab_agent import scenes
from tab_agent.api import downloads
from tab_agent.api.deps import DataRootDep, SettingsDep
from tab_common.auth import Tenant, TenantDep
from tab_common.errors import ERROR_RESPONSES, InvalidInput, ServiceError
from tab_schemas.common import SCENE_ID_MAX_LENGTH, SCENE_ID_PATTERN, SceneId
from tab_schemas.endpoints import API_PREFIX
from tab_schemas.scene import SceneList, ScenePublic, SceneRegisterRequest

router = APIRouter(prefix=f"{API_PREFIX}/scenes", tags=["scenes"], responses=ERROR_RESPONSES)

SceneIdPath = Annotated[str, Path(min_length=1, max_length=SCENE_ID_MAX_LENGTH, pattern=SCENE_ID_PATTERN)]
_SCENE_ID: TypeAdapter[str] = TypeAdapter(SceneId)
_MAX_FRAMES: TypeAdapter[int | None] = TypeAdapter(int | None)

_UPLOAD_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["archive", "scene_id"],
    "properties": {
        "archive": {"type": "string", "format": "binary", "description": "zip or tar(.gz) of one scan"},
        "scene_id": {"type": "string", "pattern": SCENE_ID_PATTERN, "maxLength": SCENE_ID_MAX_LENGTH},
        "max_frames": {"type": "integer", "minimum": 1, "maximum": 10000},
    },
}
_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/SceneRegisterRequest"}},
            "multipart/form-data": {"schema": _UPLOAD_SCHEMA},
        },
    }
}


def _too_large(limit: int) -> ServiceError:
    return ServiceError(f"archive larger than {limit} bytes", code="payload_too_large", status_code=413,
                        details={"max_bytes": limit})


async def _spool(upload: UploadFile, target: FsPath, limit: int) -> None:
    size = 0
    with target.open("wb") as out:
        while chunk := await upload.read(1 << 20):
            size += len(chunk)
            if size > limit:
                raise _too_large(limit)
            out.write(chunk)


async def _register_upload(
    request: Request, data_root: FsPath, limit: int, max_ratio: float, tenant: Tenant
) -> ScenePublic:
    form = await request.form(max_part_size=1 << 20)
    archive = form.get("archive")
    if not isinstance(archive, UploadFile):
        raise InvalidInput("multipart field 'archive' (a file) is required", details={"param": "archive"})
    try:
        scene_id = _SCENE_ID.validate_python(form.get("scene_id"))
        raw_frames = form.get("max_frames")
        max_frames = _MAX_FRAMES.validate_python(raw_frames if raw_frames not in (None, "") else None)
    except ValidationError as exc:
        raise RequestValidationError(exc.errors()) from exc
    if max_frames is not None and not 1 <= max_frames <= 10000:
        raise InvalidInput("max_frames must lie in 1..10000", details={"param": "max_frames"})
    tmp_dir = data_root / "tmp"
    tmp_dir.mkdir(parents=True, exist_ok=True)
    folder = FsPath(tempfile.mkdtemp(dir=tmp_dir, prefix="upload-"))
    try:
        await _spool(archive, folder / "archive", limit)
        scene = await asyncio.to_thread(
            scenes.register_archive, data_root, folder / "archive", scene_id=scene_id, max_frames=max_frames,
            max_bytes=limit * 8, max_ratio=max_ratio, tenant=tenant,
        )
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return scenes.to_public(data_root, scene)


@router.post("", status_code=201, response_model=ScenePublic, openapi_extra=_BODY)
async def register_scene(
    request: Request, data_root: DataRootDep, settings: SettingsDep, tenant: TenantDep
) -> ScenePublic:
    """Register a scan: JSON `SceneRegisterRequest` for a folder under the data root, or a multipart archive."""
    if request.headers.get("content-type", "").startswith("multipart/form-data"):
        return await _register_upload(request, data_root, settings.max_upload_mb << 20, settings.max_archive_ratio,
                                      tenant)
    try:
        body = SceneRegisterRequest.model_validate_json(await request.body())
    except ValidationError as exc:
        raise RequestValidationError(exc.errors()) from exc
    scene = await asyncio.to_thread(scenes.register_folder, data_root, body, tenant.id)
    return scenes.to_public(data_root, scene)


@router.get("", response_model=SceneList)
async def get_scenes(data_root: DataRootDep, tenant: TenantDep) -> SceneList:
    """Every scene registered by the caller's tenant."""
    found = [scenes.to_public(data_root, s) for s in await asyncio.to_thread(scenes.visible_scenes, data_root,
                                                                              tenant.id)]
    return SceneList(data=found, count=len(found))


@router.get("/{scene_id}", response_model=ScenePublic)
async def get_scene(scene_id: SceneIdPath, data_root: DataRootDep, tenant: TenantDep) -> ScenePublic:
    """Frame counts, image sizes, bounds and invalid frames of a registered scene."""
    return scenes.to_public(data_root, scenes.get_scene(data_root, scene_id, tenant.id))


@router.delete("/{scene_id}", status_code=204, response_class=Response)
async def delete_scene(scene_id: SceneIdPath, data_root: DataRootDep, tenant: TenantDep) -> Response:
    """Unregister a scene (an uploaded scan's files are removed too)."""
    await asyncio.to_thread(scenes.unregister, data_root, scene_id, tenant.id)
    return Response(status_code=204)


@router.get("/{scene_id}/preview.ply", response_class=Response,
            responses={200: {"content": {"application/octet-stream": {"schema": {"type": "string",
                                                                                   "format": "binary"}}},
                             "description": "Coloured point cloud (binary PLY), aligned frame"}})
async def get_scene_preview(
    scene_id: SceneIdPath, data_root: DataRootDep, tenant: TenantDep,
    max_points: Annotated[int, Query(ge=1000, le=200_000, description="Most points returned.")] = 40_000,
) -> Response:
    """A decimated, coloured point cloud of the scan in its aligned frame (what the job viewer draws)."""
    scenes.get_scene(data_root, scene_id, tenant.id)
    return await downloads.scene_preview(data_root, scene_id, max_points)
