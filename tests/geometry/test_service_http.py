"""The geometry endpoints over HTTP: results, empty results, and every error code of the contract."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from httpx import Response

from tests.geometry.scenes import BOX_HALF, BOX_Z, COLOR_K

MASKS = [{"frame": i, "mask": f"scenes/analytic/masks/{i:05d}.png"} for i in range(3)]
EXACT = {"erode_px": 0, "drop_depth_edges": False, "sor_std_ratio": 10.0}  # SOR trims a grid's border rows


def _error(resp: Response, status: int, code: str) -> dict[str, Any]:
    assert resp.status_code == status, resp.text
    body = resp.json()["error"]
    assert body["code"] == code
    return body


def test_reconstruct_then_bbox_gives_the_box_front_face(client: TestClient) -> None:
    body = {"scene_id": "analytic", "frames": MASKS, "options": EXACT, "out": "jobs/http/box.ply"}
    resp = client.post("/v1/reconstruct", json=body)
    assert resp.status_code == 200, resp.text
    rec = resp.json()
    assert rec["status"] == "ok" and rec["cloud"] == "jobs/http/box.ply"
    st = rec["stats"]
    assert st["raw_points"] == sum(st["points_per_frame"].values()) > 0
    assert st["raw_points"] >= st["after_subsample"] >= st["after_sor"] >= st["after_dbscan"] > 0
    box = client.post("/v1/bbox", json={"cloud": "jobs/http/box.ply"}).json()
    spacing = BOX_Z[0] / 120.0
    np.testing.assert_allclose(box["aabb"]["center"], [0, 0, BOX_Z[0]], atol=spacing)
    np.testing.assert_allclose(box["aabb"]["size"][:2], [2 * BOX_HALF] * 2, atol=2 * spacing)
    assert box["aabb"]["size"][2] < 1e-3
    assert len(box["aabb"]["corners"]) == 8 and box["obb"]["size"][2] < 1e-3


def test_same_request_gives_the_same_box(client: TestClient) -> None:
    sizes = []
    for i in range(2):
        body = {"scene_id": "analytic", "frames": MASKS, "out": f"jobs/http/det{i}.ply"}
        assert client.post("/v1/reconstruct", json=body).status_code == 200
        sizes.append(client.post("/v1/bbox", json={"cloud": f"jobs/http/det{i}.ply"}).json()["aabb"])
    assert sizes[0] == sizes[1]


def test_empty_masks_give_status_empty_not_nan(client: TestClient, analytic_root: Path) -> None:
    (analytic_root / "jobs/http").mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(analytic_root / "jobs/http/empty.png"), np.zeros((COLOR_K.height, COLOR_K.width), np.uint8))
    body = {"scene_id": "analytic", "frames": [{"frame": 0, "mask": "jobs/http/empty.png"}], "out": "jobs/http/e.ply"}
    rec = client.post("/v1/reconstruct", json=body).json()
    assert (rec["status"], rec["reason"], rec["cloud"]) == ("empty", "empty_masks", None)
    assert rec["stats"]["extent"] is None and not (analytic_root / "jobs/http/e.ply").exists()
    none = client.post("/v1/reconstruct", json={"scene_id": "analytic", "frames": [], "out": "jobs/http/e.ply"})
    assert none.json()["reason"] == "no_frames"


def test_bbox_of_an_empty_cloud_is_empty(client: TestClient, analytic_root: Path) -> None:
    props = "".join(f"property float {a}\n" for a in "xyz")
    header = f"ply\nformat ascii 1.0\nelement vertex 0\n{props}end_header\n"
    (analytic_root / "jobs/http").mkdir(parents=True, exist_ok=True)
    (analytic_root / "jobs/http/none.ply").write_text(header)
    box = client.post("/v1/bbox", json={"cloud": "jobs/http/none.ply"}).json()
    assert (box["status"], box["reason"], box["aabb"], box["num_points"]) == ("empty", "empty_cloud", None, 0)
    cc = client.post("/v1/centroid-complete", json={"scene_id": "analytic", "cloud": "jobs/http/none.ply"}).json()
    assert (cc["status"], cc["selected"]) == ("empty", [])


@pytest.mark.parametrize("path", ["/v1/reconstruct", "/v1/centroid-complete", "/v1/project"])
def test_unknown_scene_is_404_scene_not_found(client: TestClient, path: str) -> None:
    bodies = {
        "/v1/reconstruct": {"scene_id": "nope", "frames": MASKS, "out": "jobs/http/x.ply"},
        "/v1/centroid-complete": {"scene_id": "nope", "cloud": "jobs/http/x.ply"},
        "/v1/project": {"scene_id": "nope", "points": [[0, 0, 1]], "frames": [0]},
    }
    _error(client.post(path, json=bodies[path]), 404, "scene_not_found")


def test_unknown_and_invalid_frames(client: TestClient) -> None:
    proj = {"scene_id": "analytic", "points": [[0, 0, 2]]}
    _error(client.post("/v1/project", json={**proj, "frames": [99]}), 404, "frame_not_found")
    body = _error(client.post("/v1/project", json={**proj, "frames": [3]}), 422, "invalid_frame")
    assert body["details"]["reason"] == "pose_missing"
    rec = {"scene_id": "analytic", "frames": [{"frame": 42, "mask": MASKS[0]["mask"]}], "out": "jobs/http/x.ply"}
    _error(client.post("/v1/reconstruct", json=rec), 404, "frame_not_found")


def test_artifact_errors(client: TestClient, analytic_root: Path) -> None:
    rec = {"scene_id": "analytic", "out": "jobs/http/x.ply"}
    missing = [{"frame": 0, "mask": "jobs/none.png"}]
    _error(client.post("/v1/reconstruct", json={**rec, "frames": missing}), 404, "artifact_not_found")
    dotdot = [{"frame": 0, "mask": "../etc/passwd"}]
    body = _error(client.post("/v1/reconstruct", json={**rec, "frames": dotdot}), 422, "validation_error")
    assert "frames.0.mask" in body["details"]["param"]
    (analytic_root / "escape.png").symlink_to("/etc/hostname")
    escape = [{"frame": 0, "mask": "escape.png"}]
    _error(client.post("/v1/reconstruct", json={**rec, "frames": escape}), 422, "invalid_artifact_ref")
    bad_out = {**rec, "frames": MASKS, "out": "jobs/http/x.txt"}
    _error(client.post("/v1/reconstruct", json=bad_out), 422, "invalid_artifact_ref")
    _error(client.post("/v1/bbox", json={"cloud": "jobs/none.ply"}), 404, "artifact_not_found")
    (analytic_root / "jobs").mkdir(exist_ok=True)
    (analytic_root / "jobs/junk.ply").write_text("not a cloud")
    _error(client.post("/v1/bbox", json={"cloud": "jobs/junk.ply"}), 422, "invalid_cloud")


def test_mask_errors(client: TestClient, analytic_root: Path) -> None:
    (analytic_root / "jobs").mkdir(exist_ok=True)
    cv2.imwrite(str(analytic_root / "jobs/small.png"), np.full((10, 10), 255, np.uint8))
    (analytic_root / "jobs/garbage.png").write_bytes(b"\x89PNG garbage")
    rec = {"scene_id": "analytic", "out": "jobs/http/x.ply"}
    body = _error(
        client.post("/v1/reconstruct", json={**rec, "frames": [{"frame": 0, "mask": "jobs/small.png"}]}),
        422,
        "mask_size_mismatch",
    )
    assert body["details"]["expected"] == [COLOR_K.width, COLOR_K.height]
    garbage = [{"frame": 0, "mask": "jobs/garbage.png"}]
    _error(client.post("/v1/reconstruct", json={**rec, "frames": garbage}), 422, "invalid_mask")


def test_bad_options_are_422(client: TestClient) -> None:
    body = {"scene_id": "analytic", "frames": MASKS, "out": "jobs/http/x.ply", "options": {"erode_px": -1}}
    _error(client.post("/v1/reconstruct", json=body), 422, "validation_error")
    _error(client.post("/v1/project", json={"scene_id": "analytic", "points": [], "frames": [0]}), 422,
           "validation_error")


@pytest.mark.parametrize("surface", ["NaN", "Infinity", "-0.1", "0", "1e309", "\"far\""])
def test_a_hostile_surface_tolerance_is_a_422_with_a_code(client: TestClient, surface: str) -> None:
    """`VisibilityOptions.surface_m` (point prompts on the target's own surface) takes a positive metre value or
    null; NaN, infinities (JSON extensions Python's parser accepts), zero, negatives and strings are refused."""
    body = '{"scene_id": "analytic", "cloud": "jobs/http/none.ply", "options": {"surface_m": ' + surface + "}}"
    resp = client.post("/v1/centroid-complete", content=body, headers={"content-type": "application/json"})
    assert resp.status_code == 422, resp.text
    assert resp.json()["error"]["code"]
