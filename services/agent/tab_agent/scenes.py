"""Scene registration behind /v1/scenes: from a folder under the data root or from an uploaded archive.

Reading and validation live in `tab_scenes`; this module maps its `SceneReadError` codes onto HTTP
statuses and builds the public view of a registered scene.
"""

from __future__ import annotations

import contextlib
import shutil
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath

from pydantic import BaseModel

from tab_common.auth import OPEN_TENANT, Tenant
from tab_common.errors import InvalidInput, NotFound, ServiceError
from tab_scenes.archive import extract_archive
from tab_scenes.errors import SceneReadError
from tab_scenes.readers import read_scene
from tab_scenes.store import (
    SceneBusy,
    SceneNotFound,
    SceneRecordCorrupt,
    delete_scene,
    list_scenes,
    load_scene,
    registration_lock,
    save_scene,
    scene_record_path,
)
from tab_schemas.errors import ErrorCode, scene_not_found_message
from tab_schemas.scene import ImageSize, InvalidFrame, SceneModel, ScenePublic, SceneRegisterRequest

UPLOAD_DIR = "scenes"
UPLOAD_MARKER = ".uploaded"
#: Top-level folders of the data root that are the services' own, never a scan a client may register.
RESERVED_DIRS = frozenset({"jobs", "cache", "registry", "tmp"})
_STATUS = {"scene_folder_not_found": 404, "archive_too_large": 413}


class UploadMarker(BaseModel):
    """`scenes/<id>/.uploaded`: which registration and tenant own an uploaded scan's files."""

    scene_id: str
    tenant: str = OPEN_TENANT


def scene_error(exc: SceneReadError) -> ServiceError:
    """The envelope error for a reader failure: its own code, 404/413 where that fits, else 422."""
    return ServiceError(exc.message, code=exc.code, status_code=_STATUS.get(exc.code, 422), details=exc.details)


def _exists(scene_id: str) -> ServiceError:
    return ServiceError(f"scene {scene_id} is already registered", code="scene_exists", status_code=409,
                        details={"scene_id": scene_id})


@contextlib.contextmanager
def _locked(data_root: Path, scene_id: str) -> Iterator[None]:
    try:
        with registration_lock(data_root, scene_id):
            yield
    except SceneBusy as exc:
        raise ServiceError(str(exc), code="scene_busy", status_code=409, details={"scene_id": scene_id}) from exc


def owner_of(scene: SceneModel) -> str:
    return scene.owner or OPEN_TENANT


def get_scene(data_root: Path, scene_id: str, tenant: str | None = None) -> SceneModel:
    """The registered scene; with `tenant`, another tenant's scene is a 404 like a missing one."""
    try:
        scene = load_scene(data_root, scene_id)
    except SceneNotFound as exc:
        raise NotFound(str(exc), code=ErrorCode.SCENE_NOT_FOUND, details={"scene_id": scene_id}) from exc
    if tenant is not None and owner_of(scene) != tenant:
        raise NotFound(scene_not_found_message(scene_id), code=ErrorCode.SCENE_NOT_FOUND,
                       details={"scene_id": scene_id})
    return scene


def read_marker(folder: Path) -> UploadMarker | None:
    """The upload marker of a folder; an old empty marker belongs to the folder's own id, open tenant."""
    path = folder / UPLOAD_MARKER
    if not path.is_file():
        return None
    try:
        return UploadMarker.model_validate_json(path.read_text())
    except ValueError:
        return UploadMarker(scene_id=folder.name)


def _check_source(data_root: Path, ref: str, tenant: str) -> None:
    """A folder registration may not point into the services' folders or into another tenant's upload."""
    parts = PurePosixPath(ref).parts
    if parts and (parts[0] in RESERVED_DIRS or (parts[0] == UPLOAD_DIR and len(parts) > 1
                                                  and parts[1].startswith("."))):
        raise InvalidInput(f"{parts[0]}/ holds the services' own files, not scans", code="path_not_allowed",
                           details={"ref": ref})
    if len(parts) > 1 and parts[0] == UPLOAD_DIR:
        marker = read_marker(data_root / UPLOAD_DIR / parts[1])
        if marker is not None and marker.tenant != tenant:
            raise NotFound(f"scene folder not found: {ref}", code="scene_folder_not_found", details={"ref": ref})


def register_folder(data_root: Path, request: SceneRegisterRequest, tenant: str = OPEN_TENANT) -> SceneModel:
    """Read the scan at `request.path`, validate it and write its registry record (409 if the id is taken)."""
    scene_id = request.scene_id or PurePosixPath(request.path).name
    with _locked(data_root, scene_id):
        return _register(data_root, request, tenant)


def _register(data_root: Path, request: SceneRegisterRequest, tenant: str) -> SceneModel:
    _check_source(data_root, request.path, tenant)
    if request.ground_truth is not None:
        _check_source(data_root, request.ground_truth, tenant)
    try:
        scene = read_scene(
            data_root, request.path, layout=request.layout, scene_id=request.scene_id, metadata=request.metadata,
            max_frames=request.max_frames, ground_truth=request.ground_truth, proposals=request.proposals,
        )
    except SceneReadError as exc:
        raise scene_error(exc) from exc
    try:
        existing = load_scene(data_root, scene.scene_id)
    except SceneNotFound:
        existing = None
    if existing is not None and (not request.replace or owner_of(existing) != tenant):
        raise _exists(scene.scene_id)
    scene = scene.model_copy(update={"owner": None if tenant == OPEN_TENANT else tenant})
    save_scene(data_root, scene)
    return scene


def tenant_storage_bytes(data_root: Path, tenant: str) -> int:
    """Bytes of the tenant's uploaded scans (what its storage quota counts)."""
    total = 0
    for marker_path in (data_root / UPLOAD_DIR).glob(f"*/{UPLOAD_MARKER}"):
        marker = read_marker(marker_path.parent)
        if marker is not None and marker.tenant == tenant:
            total += sum(p.stat().st_size for p in marker_path.parent.rglob("*") if p.is_file() and not p.is_symlink())
    return total


def register_archive(
    data_root: Path, archive: Path, *, scene_id: str, max_frames: int | None, max_bytes: int,
    max_ratio: float | None = None, tenant: Tenant | None = None,
) -> SceneModel:
    """Extract an uploaded zip/tar into `scenes/<id>/` (safely, size-limited) and register it.

    The archive may hold the scan at its top or inside one folder. The id's lock is held throughout, an id
    that is registered or whose folder exists is a 409, and a failure removes only what this upload created.
    """
    tenant_id = tenant.id if tenant else OPEN_TENANT
    staging = data_root / UPLOAD_DIR / f".{scene_id}.{uuid.uuid4().hex[:8]}"
    dest = data_root / UPLOAD_DIR / scene_id
    with _locked(data_root, scene_id):
        if scene_record_path(data_root, scene_id).exists() or dest.exists() or dest.is_symlink():
            raise _exists(scene_id)
        created = False
        try:
            extract_archive(archive, staging, max_bytes=max_bytes, max_members=200_000, max_ratio=max_ratio)
            entries = [p for p in staging.iterdir() if not p.name.startswith(".")]
            root = entries[0] if len(entries) == 1 and entries[0].is_dir() else staging
            root.rename(dest)
            created = True
            (dest / UPLOAD_MARKER).write_text(UploadMarker(scene_id=scene_id, tenant=tenant_id).model_dump_json())
            if tenant is not None and tenant_storage_bytes(data_root, tenant_id) > tenant.max_storage_mb << 20:
                raise ServiceError("this upload would exceed the tenant's storage quota",
                                   code="storage_quota_exceeded", status_code=413,
                                   details={"max_storage_mb": tenant.max_storage_mb})
            metadata = scannet_metadata(dest, scene_id)
            request = SceneRegisterRequest(
                scene_id=scene_id, path=f"{UPLOAD_DIR}/{scene_id}", max_frames=max_frames,
                metadata=None if metadata is None else f"{UPLOAD_DIR}/{scene_id}/{metadata}",
            )
            return _register(data_root, request, tenant_id)
        except SceneReadError as exc:
            raise scene_error(exc) from exc
        except BaseException:
            if created:
                shutil.rmtree(dest, ignore_errors=True)
            raise
        finally:
            shutil.rmtree(staging, ignore_errors=True)


def scannet_metadata(folder: Path, scene_id: str) -> str | None:
    """The ScanNet `<scene>.txt` of an uploaded TAB-layout scan registered under another id, if unambiguous.

    The reader looks for `<scene_id>.txt`; an archive of `scene0050_00/` uploaded as `my_room` carries
    `scene0050_00.txt` instead, the one `.txt` that is neither `intrinsic.txt` nor a numbered pose file.
    """
    if (folder / f"{scene_id}.txt").is_file():
        return None
    named = [p.name for p in folder.glob("*.txt") if p.stem != "intrinsic" and not p.stem.isdigit()]
    return named[0] if len(named) == 1 else None


def unregister(data_root: Path, scene_id: str, tenant: str | None = None) -> None:
    """Remove the registry record; an uploaded scan's files go too, but only with the registration that uploaded
    them and once no other registration (an alias) still reads them; a folder the user pointed at stays."""
    with _locked(data_root, scene_id):
        try:
            scene = get_scene(data_root, scene_id, tenant)
        except NotFound:
            if not _corrupt(data_root, scene_id):
                raise
            delete_scene(data_root, scene_id)
            return
        delete_scene(data_root, scene_id)
        folder = data_root / scene.source
        marker = read_marker(folder)
        if marker is None or marker.scene_id != scene_id:
            return
        if any(other.source == scene.source for other in list_scenes(data_root)):
            return
        shutil.rmtree(folder, ignore_errors=True)


def _corrupt(data_root: Path, scene_id: str) -> bool:
    try:
        load_scene(data_root, scene_id)
    except SceneRecordCorrupt:
        return True
    except SceneNotFound:
        return False
    return False


def to_public(data_root: Path, scene: SceneModel) -> ScenePublic:
    record = scene_record_path(data_root, scene.scene_id)
    registered = datetime.fromtimestamp(record.stat().st_mtime, UTC) if record.exists() else datetime.now(UTC)
    return ScenePublic(
        scene_id=scene.scene_id,
        layout=scene.layout,
        source=scene.source,
        num_frames=len(scene.frames),
        num_valid_frames=len(scene.valid_frames),
        color_size=ImageSize(width=scene.color_intrinsics.width, height=scene.color_intrinsics.height),
        depth_size=ImageSize(width=scene.depth_intrinsics.width, height=scene.depth_intrinsics.height),
        bounds=scene.bounds,
        invalid_frames=[
            InvalidFrame(index=f.index, name=f.name, reason=f.invalid_reason or "invalid")
            for f in scene.frames if not f.valid
        ],
        has_ground_truth=scene.ground_truth is not None,
        registered_at=registered,
    )


def visible_scenes(data_root: Path, tenant: str) -> list[SceneModel]:
    """The registered scenes of `tenant`."""
    return [s for s in list_scenes(data_root) if owner_of(s) == tenant]


__all__ = [
    "get_scene", "owner_of", "register_archive", "register_folder", "scannet_metadata", "scene_error",
    "tenant_storage_bytes", "to_public", "unregister", "visible_scenes",
]
