"""The vision service over HTTP with the oracle simulator: cache, marks, busy, bad input, readiness."""

from __future__ import annotations

import asyncio
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from tab_scenes.store import load_scene, save_scene
from tab_sim.mini_scene import LAYOUT, MINI_ID, instance_map
from tab_vision.config import Settings
from tests.utils.grants import grant_headers
from tests.vision.conftest import AppFactory


def _settings(root: Path, **kw: object) -> Settings:
    """The service over the oracle's `perfect` profile: these tests check the HTTP layer against exact boxes."""
    return Settings(TAB_DATA_DIR=root, **{"backends": ["oracle"], "oracle_profile": "perfect", **kw})


@pytest.fixture
def root(tmp_path: Path, mini_root: Path) -> Path:
    """A private copy of the mini scene (these tests write caches and break files)."""
    dst = tmp_path / "data"
    shutil.copytree(mini_root, dst, ignore=shutil.ignore_patterns("cache"))
    return dst


async def test_segment_writes_mask_artifacts_and_serves_repeats_from_the_cache(
    root: Path, make_client: AppFactory
) -> None:
    body = {"scene_id": MINI_ID, "frames": [0, 1, 2], "prompt": "chair", "threshold": 0.5}
    async with make_client(_settings(root)) as client:
        first = (await client.post("/v1/segment", json=body)).json()
        second = (await client.post("/v1/segment", json=body)).json()
        bypass = (await client.post("/v1/segment", json={**body, "use_cache": False})).json()
        metrics = (await client.get("/metrics")).text
    assert first["backend"] == "oracle"
    assert [len(r["instances"]) for r in first["results"]] == [2, 1, 0]
    inst = first["results"][0]["instances"][1]
    mask = cv2.imread(str(root / inst["mask"]), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8 and mask.shape == (240, 320) and set(np.unique(mask)) == {0, 255}
    oid = int(np.unique(instance_map(0)[mask > 0])[0]) - 1
    assert np.array_equal(mask > 0, instance_map(0) == oid + 1) and inst["area"] == int((mask > 0).sum())
    assert first["accounting"] | {"latency_ms": 0} == {**first["accounting"], "model_calls": 1, "frames": 3,
                                                      "cache_hits": 0, "images": 3, "latency_ms": 0}
    assert second["accounting"]["cache_hits"] == 3 and second["accounting"]["model_calls"] == 0
    assert all(r["cached"] for r in second["results"])
    assert [r["instances"] for r in second["results"]] == [r["instances"] for r in first["results"]]
    assert bypass["accounting"]["cache_hits"] == 0 and bypass["accounting"]["model_calls"] == 1
    assert 'tab_vision_cache_total{endpoint="segment",result="hit"}' in metrics


async def test_presence_only_writes_no_masks_and_a_later_full_request_computes_them(
    root: Path, make_client: AppFactory
) -> None:
    body = {"scene_id": MINI_ID, "frames": [0], "prompt": "table", "presence_only": True}
    async with make_client(_settings(root)) as client:
        presence = (await client.post("/v1/segment", json=body)).json()
        assert not list((root / "cache").rglob("*.png"))
        full = (await client.post("/v1/segment", json={**body, "presence_only": False})).json()
        again = (await client.post("/v1/segment", json=body)).json()
    assert presence["results"][0]["instances"][0]["mask"] is None
    assert presence["results"][0]["instances"][0]["box_xyxy"] == list(LAYOUT[0][2])
    assert full["accounting"]["cache_hits"] == 0 and full["results"][0]["instances"][0]["mask"]
    assert again["accounting"]["cache_hits"] == 1 and again["results"][0]["instances"][0]["mask"] is None


async def test_segment_points_and_detect_over_http(root: Path, make_client: AppFactory) -> None:
    points = {"scene_id": MINI_ID, "prompts": [{"frame": 0, "points": [[50, 150]]},
                                              {"frame": 2, "points": [[5, 230]]},
                                              {"frame": 1, "box_xyxy": [10, 140, 70, 235]}]}
    async with make_client(_settings(root)) as client:
        res = (await client.post("/v1/segment-points", json=points)).json()
        cached = (await client.post("/v1/segment-points", json=points)).json()
        det = (await client.post("/v1/detect", json={"scene_id": MINI_ID, "frames": [0, 1], "prompt": "chairs"})).json()
    hit, miss, boxed = res["results"]
    assert hit["box_xyxy"] == list(LAYOUT[0][0]) and hit["score"] > 0.5
    assert miss == {"frame": 2, "score": 0.0, "mask": None, "box_xyxy": None, "area": 0, "cached": False}
    assert boxed["box_xyxy"] == list(LAYOUT[1][3])
    assert cached["accounting"]["cache_hits"] == 3 and all(r["cached"] for r in cached["results"])
    assert [sorted(i["box_xyxy"] for i in r["instances"]) for r in det["results"]] == [
        sorted([list(LAYOUT[0][0]), list(LAYOUT[0][1])]), [list(LAYOUT[1][0])]]
    assert all(i["mask"] is None and i["area"] == 0 for r in det["results"] for i in r["instances"])


async def test_encode_keeps_frames_for_the_prompts_that_follow(root: Path, make_client: AppFactory) -> None:
    async with make_client(_settings(root, embedding_cache_mb=64)) as client:
        first = (await client.post("/v1/encode", json={"scene_id": MINI_ID, "frames": [0, 1, 1]})).json()
        again = (await client.post("/v1/encode", json={"scene_id": MINI_ID, "frames": [1, 2]})).json()
        seg = await client.post("/v1/segment", json={"scene_id": MINI_ID, "frames": [0, 1, 2], "prompt": "chair"})
    assert (first["encoded"], first["held"], first["reusable"]) == (2, 0, True)
    assert (again["encoded"], again["held"], again["accounting"]["frames"]) == (1, 1, 2)
    assert seg.status_code == 200 and [len(r["instances"]) for r in seg.json()["results"]] == [2, 1, 0]
    async with make_client(_settings(root, embedding_cache_mb=0)) as client:
        off = (await client.post("/v1/encode", json={"scene_id": MINI_ID, "frames": [0]})).json()
    assert (off["encoded"], off["reusable"], off["accounting"]["model_calls"]) == (0, False, 0)


async def test_marks_draw_one_distinct_id_patch_per_instance(root: Path, make_client: AppFactory) -> None:
    marks = [{"id": i, "box_xyxy": list(map(float, LAYOUT[0][oid]))} for i, oid in enumerate((0, 1, 2))]
    async with make_client(_settings(root)) as client:
        res = (await client.post("/v1/marks", json={"scene_id": MINI_ID, "frame": 0, "marks": marks})).json()
        target = (await client.post("/v1/marks", json={"scene_id": MINI_ID, "frame": 0, "marks": marks[1:2],
                                                        "style": "target", "out": "jobs/j1/target.png"},
                                    headers=grant_headers(root, "j1"))).json()
    assert (res["width"], res["height"]) == (320, 240)
    img = cv2.cvtColor(cv2.imread(str(root / res["image"])), cv2.COLOR_BGR2RGB).astype(int)
    patches = []
    for m in marks:
        x1, y1, x2, y2 = map(int, m["box_xyxy"])
        assert np.abs(img[y1 + 1, (x1 + x2) // 2] - (255, 0, 0)).max() < 60  # red outline on the top edge
        cx, cy = (x1 + x2) // 2, (y1 + y2) // 2
        patch = img[cy - 9 : cy + 10, cx - 9 : cx + 10]
        orange = (np.abs(patch - (255, 140, 0)).max(axis=2) < 40).mean()
        white = (patch.min(axis=2) > 200).mean()
        assert orange > 0.2 and white > 0.02  # an orange patch with white digits at the box centre
        patches.append(patch.min(axis=2) > 200)
    assert not np.array_equal(patches[0], patches[1]) and not np.array_equal(patches[1], patches[2])
    assert target["image"] == "jobs/j1/target.png"
    timg = cv2.cvtColor(cv2.imread(str(root / target["image"])), cv2.COLOR_BGR2RGB).astype(int)
    x1, y1, x2, y2 = LAYOUT[0][1]
    cx, cy = (x1 + x2) // 2, (y1 + y2) // 2
    assert np.abs(timg[y1 + 1, cx] - (255, 0, 0)).max() < 60
    assert (np.abs(timg[cy - 9 : cy + 10, cx - 9 : cx + 10] - (255, 140, 0)).max(axis=2) < 40).mean() == 0
    x1, y1, x2, y2 = LAYOUT[0][2]
    assert np.abs(timg[y1 + 1, (x1 + x2) // 2] - (255, 0, 0)).max() > 100  # the other instances stay unboxed


async def test_box_views_draw_only_edges_in_front_of_the_camera_two_tiles_a_row(
    root: Path, make_client: AppFactory
) -> None:
    """Frame 0 (320x240, tiles are 648x484: x2.025): a square's 4 edges; frame 1: an edge behind the camera is
    not drawn. Three views make a 2x2 sheet with the last tile black."""
    square = [[100.0, 60.0], [200.0, 60.0], [200.0, 160.0], [100.0, 160.0]] * 2
    edges = [[0, 1], [1, 2], [2, 3], [3, 0]]
    behind = [1.0, 1.0, -1.0, 1.0] + [1.0] * 4
    body = {"scene_id": MINI_ID, "edges": edges, "out": "jobs/j1/box_views.png",
            "views": [{"frame": 0, "pixels": square, "depths": [1.0] * 8},
                      {"frame": 1, "pixels": square, "depths": behind},
                      {"frame": 2, "pixels": square, "depths": [1.0] * 8}]}
    async with make_client(_settings(root)) as client:
        res = (await client.post("/v1/box-views", json=body, headers=grant_headers(root, "j1"))).json()
        unsigned = await client.post("/v1/box-views", json=body)
        wild = await client.post("/v1/box-views", json={**body, "out": None, "views": [
            {"frame": 0, "pixels": [[1e300, -1e300]] * 8, "depths": [1.0] * 8}]})
        bad_corner = await client.post("/v1/box-views", json={**body, "edges": [[0, 8]]})
    assert (res["image"], res["width"], res["height"]) == ("jobs/j1/box_views.png", 1296, 968)
    img = cv2.cvtColor(cv2.imread(str(root / res["image"])), cv2.COLOR_BGR2RGB).astype(int)

    def green(x: float, y: float, tile: int) -> bool:
        ox, oy = (tile % 2) * 648, (tile // 2) * 484
        return bool(np.abs(img[round(oy + y * 484 / 240), round(ox + x * 648 / 320)] - (0, 255, 0)).max() < 80)

    assert all(green(x, y, 0) for x, y in ((150, 60), (200, 110), (150, 160), (100, 110)))
    assert green(150, 60, 1) and not green(200, 110, 1) and not green(150, 160, 1)
    assert img[484:, 648:].max() == 0
    assert unsigned.status_code == 403
    assert wild.status_code == 200
    assert bad_corner.status_code == 422


async def test_a_full_replica_answers_429_busy_with_retry_after(root: Path, make_client: AppFactory) -> None:
    settings = _settings(root, max_concurrency=1, retry_after_s=2, oracle_batch_cost_s=0.3)
    body = {"scene_id": MINI_ID, "frames": [0], "prompt": "chair", "use_cache": False}
    async with make_client(settings) as client:
        answers = await asyncio.gather(*(client.post("/v1/segment", json=body) for _ in range(3)))
        after = await client.post("/v1/segment", json=body)
    codes = sorted(a.status_code for a in answers)
    assert codes == [200, 429, 429] and after.status_code == 200
    busy = next(a for a in answers if a.status_code == 429)
    assert busy.json()["error"]["code"] == "busy" and busy.headers["Retry-After"] == "2"


@pytest.mark.parametrize(
    ("path", "body", "status", "code"),
    [
        ("/v1/segment", {"scene_id": "nope", "frames": [0], "prompt": "chair"}, 404, "scene_not_found"),
        ("/v1/segment", {"scene_id": MINI_ID, "frames": [0, 99], "prompt": "chair"}, 404, "frame_not_found"),
        ("/v1/segment", {"scene_id": MINI_ID, "frames": [0], "prompt": ""}, 422, "validation_error"),
        ("/v1/segment", {"scene_id": MINI_ID, "frames": [0], "prompt": "   "}, 422, "validation_error"),
        ("/v1/segment", {"scene_id": MINI_ID, "frames": [0], "prompt": "chair", "threshold": 1.5}, 422,
         "validation_error"),
        ("/v1/detect", {"scene_id": MINI_ID, "frames": [0], "prompt": "chair", "threshold": -0.1}, 422,
         "validation_error"),
        ("/v1/segment", {"scene_id": MINI_ID, "frames": [0], "prompt": "chair", "backend": "sam9"}, 422,
         "unknown_backend"),
        ("/v1/segment-points", {"scene_id": MINI_ID, "prompts": [{"frame": 0}]}, 422, "validation_error"),
        ("/v1/segment-points", {"scene_id": MINI_ID, "prompts": [{"frame": 7, "points": [[1, 1]]}]}, 404,
         "frame_not_found"),
        ("/v1/marks", {"scene_id": MINI_ID, "frame": 0, "marks": [], "out": "../x.png"}, 422, "validation_error"),
        ("/v1/encode", {"scene_id": "nope", "frames": [0]}, 404, "scene_not_found"),
        ("/v1/encode", {"scene_id": "../" + MINI_ID, "frames": [0]}, 422, "validation_error"),
        ("/v1/encode", {"scene_id": "s" * 300, "frames": [0]}, 422, "validation_error"),
        ("/v1/encode", {"scene_id": MINI_ID, "frames": [0, 99]}, 404, "frame_not_found"),
        ("/v1/encode", {"scene_id": MINI_ID, "frames": []}, 422, "validation_error"),
        ("/v1/encode", {"scene_id": MINI_ID, "frames": [-1]}, 422, "validation_error"),
        ("/v1/encode", {"scene_id": MINI_ID, "frames": [1.5]}, 422, "validation_error"),
        ("/v1/encode", {"scene_id": MINI_ID, "frames": ["NaN"]}, 422, "validation_error"),
        ("/v1/encode", {"scene_id": MINI_ID, "frames": [0] * 2001}, 422, "validation_error"),
        ("/v1/encode", {"scene_id": MINI_ID, "frames": [0], "backend": "sam9"}, 422, "unknown_backend"),
        ("/v1/encode", {"scene_id": MINI_ID, "frames": [0], "extra": 1}, 422, "validation_error"),
    ],
)
async def test_bad_input_gets_a_4xx_with_a_code(
    root: Path, make_client: AppFactory, path: str, body: dict, status: int, code: str
) -> None:
    async with make_client(_settings(root)) as client:
        res = await client.post(path, json=body)
    assert (res.status_code, res.json()["error"]["code"]) == (status, code)


async def test_unreadable_image_is_422_image_unreadable(root: Path, make_client: AppFactory) -> None:
    (root / "scenes" / MINI_ID / "00001.jpg").write_bytes(b"not a jpeg")
    async with make_client(_settings(root)) as client:
        res = await client.post("/v1/marks", json={"scene_id": MINI_ID, "frame": 1, "marks": []})
    assert (res.status_code, res.json()["error"]["code"]) == (422, "image_unreadable")


async def test_scene_without_ground_truth_is_a_422_for_the_oracle(root: Path, make_client: AppFactory) -> None:
    scene = load_scene(root, MINI_ID)
    save_scene(root, scene.model_copy(update={"ground_truth": None}))
    async with make_client(_settings(root)) as client:
        res = await client.post("/v1/segment", json={"scene_id": MINI_ID, "frames": [0], "prompt": "chair"})
    assert (res.status_code, res.json()["error"]["code"]) == (422, "ground_truth_missing")


async def test_readyz_and_backends_report_each_backend(root: Path, make_client: AppFactory) -> None:
    async with make_client(_settings(root, backends=["oracle", "sam3"], sam3_model=str(root / "missing"),
                                     local_files_only=True)) as client:
        ready = await client.get("/readyz")
        listing = (await client.get("/v1/backends")).json()
        res = await client.post("/v1/segment", json={"scene_id": MINI_ID, "frames": [0], "prompt": "chair",
                                                     "backend": "sam3"})
    checks = {c["name"]: c for c in ready.json()["checks"]}
    assert ready.status_code == 503 and checks["backend:oracle"]["ok"] and not checks["backend:sam3"]["ok"]
    assert {(b["name"], b["kind"]) for b in listing["data"]} == {
        ("oracle", "segment"), ("oracle", "segment_points"), ("oracle", "detect")}
    assert listing["default_segment"] == "oracle"
    assert (res.status_code, res.json()["error"]["code"]) == (503, "unavailable")
