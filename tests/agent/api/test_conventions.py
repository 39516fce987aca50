"""API conventions: 202 + Location, Retry-After while active, links as served URLs, cancel vs delete, monotonic
progress with real `progress` events, documented request fields, and the exports of a finished job."""

from __future__ import annotations

import io
import json
from pathlib import Path

import httpx
import numpy as np
from plyfile import PlyData

from tab_agent.config import Settings
from tab_agent.pipeline.context import JobContext
from tab_agent.preview import UNSEEN, colour_points, scene_cloud
from tab_scenes.io import read_color
from tab_schemas.agent import GroundRequest, GroundResult, JobPublic
from tab_schemas.scene import SceneModel
from tests.agent.helpers import a_result, cancellable_pipeline, ok_pipeline, running_worker, wait_terminal


async def _submit(client: httpx.AsyncClient, scene_id: str, **extra: str) -> httpx.Response:
    response = await client.post("/v1/ground", json={"scene_id": scene_id, "query": "the red chair", **extra})
    assert response.status_code == 202, response.text
    return response


async def test_accepted_has_location_retry_after_and_links(client: httpx.AsyncClient, scene_id: str) -> None:
    response = await _submit(client, scene_id)
    job_id = response.json()["job_id"]
    assert response.headers["location"] == f"/v1/jobs/{job_id}" and response.headers["retry-after"] == "1"
    links = response.json()["links"]
    assert (links["events"], links["cancel"], links["viewer"]) == (
        f"/v1/jobs/{job_id}/events", f"/v1/jobs/{job_id}/cancel", f"/viewer/jobs/{job_id}")
    queued = await client.get(response.headers["location"])
    assert queued.headers["retry-after"] == "1" and queued.json()["links"]["exports"] == {}


async def test_finished_job_links_download_and_no_retry_after(
    client: httpx.AsyncClient, settings: Settings, scene_id: str
) -> None:
    async with running_worker(settings, ok_pipeline):
        job_id = (await _submit(client, scene_id)).json()["job_id"]
        await wait_terminal(client, job_id)
    answer = await client.get(f"/v1/jobs/{job_id}")
    assert "retry-after" not in answer.headers
    job = JobPublic.model_validate(answer.json())
    assert job.links is not None and set(job.links.exports) == {"target.ply", "box.ply", "scanrefer.json"}
    listed = (await client.get("/v1/jobs")).json()["data"][0]
    assert listed["links"] == answer.json()["links"]


async def _stages_pipeline(request: GroundRequest, ctx: JobContext) -> GroundResult:
    """The real skill's shape: MGE at 0.9 is followed by the final reconstruction's 0.8."""
    for stage, progress in (("parse", 0.05), ("mge", 0.9), ("reconstruct", 0.8), ("bbox", 0.97)):
        await ctx.set_stage(stage, progress)
    return a_result()


async def test_progress_is_monotonic_and_progress_events_are_sent(
    client: httpx.AsyncClient, settings: Settings, scene_id: str
) -> None:
    async with running_worker(settings, _stages_pipeline):
        job_id = (await _submit(client, scene_id)).json()["job_id"]
        await wait_terminal(client, job_id)
    frames = [block for block in (await client.get(f"/v1/jobs/{job_id}/events")).text.split("\n\n") if block]
    events = [json.loads(line[6:]) for block in frames for line in block.splitlines() if line.startswith("data: ")]
    progress = [(e["stage"], e["data"]["progress"]) for e in events if e["type"] == "progress"]
    assert progress == [("parse", 0.05), ("mge", 0.9), ("reconstruct", 0.9), ("bbox", 0.97)]


async def test_cancel_and_delete_are_different(client: httpx.AsyncClient, settings: Settings, scene_id: str) -> None:
    async with running_worker(settings, cancellable_pipeline):
        job_id = (await _submit(client, scene_id)).json()["job_id"]
        while (await client.get(f"/v1/jobs/{job_id}")).json()["status"] != "running":
            pass
        active = await client.delete(f"/v1/jobs/{job_id}")
        assert active.status_code == 409 and active.json()["error"]["code"] == "job_active"
        assert (await client.post(f"/v1/jobs/{job_id}/cancel")).status_code == 202
        job = await wait_terminal(client, job_id, timeout_s=5)
    assert job.status.value == "cancelled"
    folder = settings.data_dir / "jobs" / job_id
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "trace.json").write_text("{}")
    assert (await client.delete(f"/v1/jobs/{job_id}")).status_code == 204
    assert not folder.exists()
    gone = await client.get(f"/v1/jobs/{job_id}")
    assert gone.status_code == 404 and gone.json()["error"]["code"] == "job_not_found"
    assert job_id not in [j["job_id"] for j in (await client.get("/v1/jobs")).json()["data"]]
    assert (await client.get(f"/v1/jobs/{job_id}/events")).status_code == 404


async def test_openapi_documents_every_request_field_and_the_202(client: httpx.AsyncClient) -> None:
    spec = (await client.get("/openapi.json")).json()
    schemas = spec["components"]["schemas"]
    for model in ("GroundRequest", "GroundOptions"):
        for name, schema in schemas[model]["properties"].items():
            assert schema.get("description") and schema.get("examples"), f"{model}.{name}"
    accepted = spec["paths"]["/v1/ground"]["post"]["responses"]["202"]
    assert {"Location", "Retry-After"} <= set(accepted["headers"]) and "Accepted" in accepted["description"]
    assert "/v1/jobs/{job_id}/cancel" in spec["paths"] and "delete" in spec["paths"]["/v1/jobs/{job_id}"]


async def test_exports_box_mesh_and_scanrefer_keyed_by_ids(
    client: httpx.AsyncClient, settings: Settings, scene_id: str
) -> None:
    async with running_worker(settings, ok_pipeline):
        job_id = (await _submit(client, scene_id, object_id="7", ann_id="2")).json()["job_id"]
        job = await wait_terminal(client, job_id)
    assert job.result is not None
    mesh = PlyData.read(io.BytesIO((await client.get(f"/v1/jobs/{job_id}/exports/box.ply")).content))
    vertices = np.stack([mesh["vertex"][a] for a in "xyz"], axis=1)
    assert len(vertices) == 8 and len(mesh["face"]) == 12
    assert np.allclose(vertices.min(0), [0.8, 1.8, 0.1]) and np.allclose(vertices.max(0), [1.2, 2.2, 0.9])
    pred = (await client.get(f"/v1/jobs/{job_id}/exports/scanrefer.json")).json()
    assert [(p["scene_id"], p["object_id"], p["ann_id"], len(p["bbox"])) for p in pred] == [(scene_id, "7", "2", 8)]
    assert np.allclose(sorted(map(tuple, pred[0]["bbox"])), sorted(map(tuple, vertices)), atol=1e-5)
    missing = await client.get(f"/v1/jobs/{job_id}/exports/target.ply")
    assert missing.status_code == 404 and missing.json()["error"]["code"] == "artifact_not_found"
    queued = (await _submit(client, scene_id)).json()["job_id"]
    early = await client.get(f"/v1/jobs/{queued}/exports/box.ply")
    assert early.status_code == 409 and early.json()["error"]["code"] == "job_has_no_result"
    bad = await client.get(f"/v1/jobs/{job_id}/exports/secret.txt")
    assert bad.status_code == 422


def test_colour_points_takes_the_pixel_that_sees_a_point(synthetic_root: Path, synth_clean: SceneModel) -> None:
    points, colours = scene_cloud(synthetic_root, synth_clean, max_points=5000, frames=4)
    assert 1000 < len(points) <= 5000 and colours.std() > 5
    frame = synth_clean.valid_frames[0]
    again = colour_points(synthetic_root, synth_clean, points, [frame.index])
    seen = (again != np.asarray(UNSEEN)).any(axis=1)
    assert seen.mean() > 0.05
    palette = {tuple(c) for c in read_color(synthetic_root, frame).reshape(-1, 3)[::7]}
    assert np.mean([tuple(c) in palette for c in again[seen][:200]]) > 0.5
    far = colour_points(synthetic_root, synth_clean, np.array([[1e3, 1e3, 1e3]]), [frame.index])
    assert tuple(far[0]) == UNSEEN


async def test_scene_preview_is_a_coloured_ply(client: httpx.AsyncClient, scene_id: str) -> None:
    response = await client.get(f"/v1/scenes/{scene_id}/preview.ply", params={"max_points": 1000})
    assert response.status_code == 200
    ply = PlyData.read(io.BytesIO(response.content))
    assert {"red", "green", "blue"} <= {p.name for p in ply["vertex"].properties}
    assert (await client.get("/v1/scenes/nope/preview.ply")).json()["error"]["code"] == "scene_not_found"
