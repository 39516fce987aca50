"""Tool services: outputs only in the granted job folder, the service token, body and option limits, no 5xx.

Each test reproduces a defect of issue 19 (it failed before the fix): the request that overwrote a scene's
registration or another job's artifacts, the values that answered 500.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tab_common.auth import ServiceTokens
from tab_geometry.config import Settings as GeometrySettings
from tab_geometry.main import create_app as geometry_app
from tab_vision.config import Settings as VisionSettings
from tab_vision.main import create_app as vision_app
from tests.security.conftest import MINI_ID, TOKEN
from tests.utils.grants import grant_headers

MASKS = [{"frame": i, "mask": f"scenes/analytic/masks/{i:05d}.png"} for i in range(3)]
LONG = "a" * 300


def _code(response: object) -> str:
    return str(response.json()["error"]["code"])


def _marks(out: str | None = None, **extra: object) -> dict[str, object]:
    body: dict[str, object] = {"scene_id": MINI_ID, "frame": 0, "marks": [{"id": 0, "box_xyxy": [1, 1, 20, 20]}]}
    return {**body, **({"out": out} if out else {}), **extra}


def test_marks_cannot_overwrite_a_scene_registration(vision: TestClient, tool_root: Path) -> None:
    record = tool_root / "registry" / "scenes" / f"{MINI_ID}.json"
    before = record.read_bytes()
    ungranted = vision.post("/v1/marks", json=_marks(f"registry/scenes/{MINI_ID}.json"))
    granted = vision.post("/v1/marks", json=_marks(f"registry/scenes/{MINI_ID}.json"),
                          headers=grant_headers(tool_root, "job1"))
    assert (ungranted.status_code, _code(ungranted)) == (403, "write_not_granted")
    assert (granted.status_code, _code(granted)) == (403, "write_not_granted")
    assert record.read_bytes() == before
    assert vision.post("/v1/segment", json={"scene_id": MINI_ID, "frames": [0], "prompt": "chair"}).status_code == 200


def test_outputs_go_only_into_the_granted_job_folder(vision: TestClient, geometry: TestClient, tool_root: Path) -> None:
    other = tool_root / "jobs" / "other"
    other.mkdir(parents=True)
    (other / "result.json").write_text("{}")
    (other / "target.ply").write_text("ply")
    mine = grant_headers(tool_root, "mine")
    forged = {"X-Write-Grant": "other." + "0" * 64}
    for headers in (mine, forged):
        answer = vision.post("/v1/marks", json=_marks("jobs/other/result.png"), headers=headers)
        assert (answer.status_code, _code(answer)) == (403, "write_not_granted")
        body = {"scene_id": "analytic", "frames": MASKS, "out": "jobs/other/target.ply"}
        answer = geometry.post("/v1/reconstruct", json=body, headers=headers)
        assert (answer.status_code, _code(answer)) == (403, "write_not_granted")
    assert (other / "result.json").read_text() == "{}" and (other / "target.ply").read_text() == "ply"
    ok = vision.post("/v1/marks", json=_marks("jobs/mine/views/m.png"), headers=mine)
    assert ok.status_code == 200 and ok.json()["image"] == "jobs/mine/views/m.png"
    assert (tool_root / "jobs/mine/views/m.png").is_file()


def test_marks_out_onto_a_folder_or_a_link_out_of_the_job_is_refused(vision: TestClient, tool_root: Path) -> None:
    mine = grant_headers(tool_root, "mine")
    (tool_root / "jobs/mine/dir.png").mkdir(parents=True)
    folder = vision.post("/v1/marks", json=_marks("jobs/mine/dir.png"), headers=mine)
    assert (folder.status_code, _code(folder)) == (422, "invalid_artifact_ref")
    (tool_root / "jobs/mine/escape").symlink_to(tool_root / "registry")
    link = vision.post("/v1/marks", json=_marks("jobs/mine/escape/x.png"), headers=mine)
    assert (link.status_code, _code(link)) == (403, "write_not_granted")
    txt = vision.post("/v1/marks", json=_marks("jobs/mine/x.json"), headers=mine)
    assert (txt.status_code, _code(txt)) == (422, "invalid_artifact_ref")


@pytest.mark.parametrize("service", ["vision", "geometry"])
def test_service_token_is_required_when_configured(service: str, tool_root: Path) -> None:
    if service == "vision":
        app = vision_app(VisionSettings(TAB_DATA_DIR=tool_root, backends=["oracle"], warmup=False,
                                        TAB_SERVICE_TOKEN=TOKEN))
        path, body = "/v1/segment", {"scene_id": MINI_ID, "frames": [0], "prompt": "chair"}
    else:
        app = geometry_app(GeometrySettings(TAB_DATA_DIR=tool_root, TAB_SERVICE_TOKEN=TOKEN))
        path, body = "/v1/project", {"scene_id": "analytic", "points": [[0, 0, 2]], "frames": [0]}
    with TestClient(app) as client:
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN}):
            answer = client.post(path, json=body, headers=headers)
            assert (answer.status_code, _code(answer)) == (401, "unauthorized"), headers
            assert answer.headers["WWW-Authenticate"] == "Bearer"
        assert client.post(path, json=body, headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
        assert client.get("/healthz").status_code == 200


def test_grants_signed_with_the_service_token_differ_from_open_mode(tool_root: Path) -> None:
    app = vision_app(VisionSettings(TAB_DATA_DIR=tool_root, backends=["oracle"], warmup=False,
                                    TAB_SERVICE_TOKEN=TOKEN))
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with TestClient(app) as client:
        open_grant = client.post("/v1/marks", json=_marks("jobs/j/m.png"), headers={**auth,
                                 **grant_headers(tool_root, "j")})
        signed = client.post("/v1/marks", json=_marks("jobs/j/m.png"), headers={**auth, **grant_headers(
            tool_root, "j", ServiceTokens(TOKEN))})
    assert (open_grant.status_code, signed.status_code) == (403, 200)


def test_long_path_components_are_422_not_500(vision: TestClient, geometry: TestClient, tool_root: Path) -> None:
    mine = grant_headers(tool_root, "mine")
    answers = [
        vision.post("/v1/marks", json=_marks(f"jobs/mine/{LONG}.png"), headers=mine),
        vision.post("/v1/marks", json=_marks(marks=[{"id": 0, "box_xyxy": [1, 1, 5, 5], "mask": f"x/{LONG}"}])),
        geometry.post("/v1/bbox", json={"cloud": f"jobs/{LONG}.ply"}),
        geometry.post("/v1/reconstruct", json={"scene_id": "analytic", "frames": [{"frame": 0, "mask": f"{LONG}.png"}],
                                               "out": "jobs/mine/t.ply"}, headers=mine),
        geometry.post("/v1/centroid-complete", json={"scene_id": "analytic", "cloud": f"{LONG}/c.ply"}),
    ]
    assert [a.status_code for a in answers] == [422] * len(answers), [a.text for a in answers]


@pytest.mark.parametrize("bad", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_points_and_boxes_are_422(vision: TestClient, bad: str) -> None:
    points = f'{{"scene_id": "{MINI_ID}", "prompts": [{{"frame": 0, "points": [[{bad}, 3]]}}]}}'
    boxes = f'{{"scene_id": "{MINI_ID}", "prompts": [{{"frame": 0, "box_xyxy": [0, 0, {bad}, 4]}}]}}'
    marks = f'{{"scene_id": "{MINI_ID}", "frame": 0, "marks": [{{"id": 0, "box_xyxy": [0, {bad}, 5, 5]}}]}}'
    json_headers = {"content-type": "application/json"}
    for path, body in (("/v1/segment-points", points), ("/v1/segment-points", boxes), ("/v1/marks", marks)):
        answer = vision.post(path, content=body, headers=json_headers)
        assert answer.status_code == 422, (path, answer.text)


def test_geometry_options_have_upper_bounds_and_seed_is_non_negative(geometry: TestClient, tool_root: Path) -> None:
    mine = grant_headers(tool_root, "mine")
    for options in ({"dbscan_eps_m": 1e9}, {"seed": -1}, {"max_points": 10**9}, {"sor_neighbors": 10**6}):
        body = {"scene_id": "analytic", "frames": MASKS, "out": "jobs/mine/t.ply", "options": options}
        answer = geometry.post("/v1/reconstruct", json=body, headers=mine)
        assert (answer.status_code, _code(answer)) == (422, "validation_error"), options
    body = {"scene_id": "analytic", "cloud": "jobs/x.ply", "options": {"seed": -1}}
    assert geometry.post("/v1/centroid-complete", json=body).status_code == 422


def test_json_bodies_over_the_limit_are_413_before_parsing(tool_root: Path) -> None:
    app = geometry_app(GeometrySettings(TAB_DATA_DIR=tool_root, max_body_kb=64))
    big = '{"scene_id": "analytic", "frames": [0], "points": [' + ",".join(["[0,0,2]"] * 20000) + "]}"
    with TestClient(app) as client:
        declared = client.post("/v1/project", content=big, headers={"content-type": "application/json"})
        chunked = client.post("/v1/project", content=iter([big.encode()[i:i + 4096] for i in range(0, len(big), 4096)]),
                              headers={"content-type": "application/json"})
    for answer in (declared, chunked):
        assert (answer.status_code, _code(answer)) == (413, "payload_too_large"), answer.text


def test_vlm_proxy_refuses_a_40_mb_chat_body() -> None:
    from tab_vlm.config import Settings as VLMSettings
    from tab_vlm.main import create_app as vlm_app

    body = '{"messages": [{"role": "user", "content": "' + "x" * (5 << 20) + '"}]}'
    with TestClient(vlm_app(VLMSettings(base_url="http://127.0.0.1:9/v1", model="m"))) as client:
        answer = client.post("/v1/chat", content=body, headers={"content-type": "application/json"})
    assert (answer.status_code, _code(answer)) == (413, "payload_too_large")
