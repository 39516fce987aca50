"""Every endpoint against the simulated VLM on a synthetic scene.

The proxy is what is tested, so the simulated VLM runs its `perfect` profile: then its answers follow the ground
truth of the shown frames exactly (the honest judgments themselves are tested in tests/sim/vlm)."""

from __future__ import annotations

import json
import uuid
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import pytest

from tab_scenes.groundtruth import load_queries
from tab_sim.vlm.config import SimVLMSettings
from tab_sim.vlm.knowledge import SimKnowledge
from tests.vlm.conftest import proxy_over_socket, proxy_with_sim


class Truth:
    """Ground truth read straight from the scene's files (visible.json, instance masks), independent of the sim."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.k = SimKnowledge(root)
        self.scene = self.k.scenes()[0]
        gt = self.root / self.scene.ground_truth
        self.visible = {int(k): set(v) for k, v in json.loads((gt / "visible.json").read_text()).items()}
        self.objects = json.loads((gt / "objects.json").read_text())["objects"]
        labels = Counter(o["label"] for o in self.objects if not o["structural"])
        shown = Counter(i for ids in self.visible.values() for i in ids)
        n = len(self.scene.frames)
        unique = [o for o in self.objects if not o["structural"] and labels[o["label"]] == 1 and 1 < shown[o["id"]] < n]
        if not unique:
            pytest.skip("the synthetic scene has no unique, partly visible object class")
        self.target = max(unique, key=lambda o: shown[o["id"]])

    def frames(self) -> list[dict[str, Any]]:
        return [{"frame": f.index, "image": f.color} for f in self.scene.frames]

    def shows(self, frame: int, oid: int | None = None) -> bool:
        return (self.target["id"] if oid is None else oid) in self.visible.get(frame, set())

    def box(self, frame: int, oid: int) -> list[float]:
        mask = cv2.imread(str(self.root / self.scene.ground_truth / "instances" / f"{frame:05d}.png"),
                          cv2.IMREAD_UNCHANGED)
        x, y, w, h = cv2.boundingRect((mask == oid + 1).astype("uint8"))
        return [float(x), float(y), float(x + w), float(y + h)]

    def parsed(self) -> dict[str, Any]:
        return {"target_class": self.target["label"], "attributes": [], "conditions": [],
                "scene_feature": f"There is a {self.target['label']}."}

    @property
    def query(self) -> str:
        return f"the {self.target['label']} in this room"


@pytest.fixture(scope="module")
def truth(scene_root: Path) -> Truth:
    return Truth(scene_root)


async def test_parse_query_finds_the_class_and_registered_queries(scene_root: Path, truth: Truth) -> None:
    async with proxy_with_sim(scene_root) as (client, _):
        body = (await client.post("/v1/parse-query", json={"query": truth.query})).json()
        assert body["status"] == "ok" and body["parsed"]["target_class"] == truth.target["label"]
        for registered in load_queries(scene_root, truth.scene)[:3]:
            body = (await client.post("/v1/parse-query", json={"query": registered.description})).json()
            assert body["parsed"]["target_class"] == registered.target_class
            assert len(body["parsed"]["conditions"]) == len(registered.conditions)


async def test_scene_filter_and_score_follow_visibility(scene_root: Path, truth: Truth) -> None:
    async with proxy_with_sim(scene_root) as (client, _):
        request = {"query": truth.query, "parsed": truth.parsed(), "frames": truth.frames()}
        filtered = (await client.post("/v1/scene-filter", json=request)).json()["results"]
        scored = (await client.post("/v1/score", json=request)).json()["results"]
    assert [r["answer"] for r in filtered] == [truth.shows(f["frame"]) for f in truth.frames()]
    for result in scored:
        if truth.shows(result["frame"]):
            assert result["is_present"] is True and result["score"] >= 3.0
        else:
            assert (result["is_present"], result["score"]) == (False, 0.0)


async def test_verify_track_reidentifies_the_boxed_instance(scene_root: Path, truth: Truth) -> None:
    tid = truth.target["id"]
    shown = [f.index for f in truth.scene.frames if truth.shows(f.index)]
    hidden = [f.index for f in truth.scene.frames if not truth.shows(f.index)]
    clip = [{"frame": i, "image": truth.scene.frames[i].color, "box_xyxy": truth.box(i, tid)} for i in shown[:2]]
    async with proxy_with_sim(scene_root) as (client, _):
        for candidate, expected in ((shown[-1], True), (hidden[0], False)):
            body = (await client.post("/v1/verify-track", json={
                "query": truth.query, "parsed": truth.parsed(), "reference_clip": clip,
                "candidate": {"frame": candidate, "image": truth.scene.frames[candidate].color}})).json()
            assert (body["status"], body["answer"]) == ("ok", expected), candidate


def _marked_image(truth: Truth, frame: int, ids: list[int]) -> tuple[str, list[dict[str, Any]]]:
    """Write a Set-of-Marks image of `ids` under jobs/ and return its ref and the marks."""
    img = cv2.imread(str(truth.root / truth.scene.frames[frame].color))
    marks = []
    for mark_id, oid in enumerate(ids):
        box = truth.box(frame, oid)
        cv2.rectangle(img, (int(box[0]), int(box[1])), (int(box[2]), int(box[3])), (0, 0, 255), 5)
        cv2.putText(img, str(mark_id), (int(box[0]) + 8, int(box[1]) + 40), cv2.FONT_HERSHEY_SIMPLEX, 1.4,
                    (255, 255, 255), 3)
        marks.append({"id": mark_id, "box_xyxy": box})
    ref = f"jobs/vlm-test-{uuid.uuid4().hex}/marks_{frame:05d}.png"
    (truth.root / ref).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(truth.root / ref), img)
    return ref, marks


def _others(truth: Truth, frame: int, n: int) -> list[int]:
    structural = {o["id"] for o in truth.objects if o["structural"]}
    return [i for i in sorted(truth.visible[frame]) if i not in structural and i != truth.target["id"]][:n]


async def test_select_mark_picks_the_target_or_none(scene_root: Path, truth: Truth) -> None:
    frame = next(f.index for f in truth.scene.frames if truth.shows(f.index) and len(_others(truth, f.index, 2)) == 2)
    ids = [*_others(truth, frame, 2), truth.target["id"]]
    ref, marks = _marked_image(truth, frame, ids)
    no_target, no_marks = _marked_image(truth, frame, ids[:2])
    async with proxy_with_sim(scene_root, max_pixels=640 * 480) as (client, _):
        body = (await client.post("/v1/select-mark", json={
            "query": truth.query, "parsed": truth.parsed(), "image": {"frame": frame, "image": ref},
            "marks": marks})).json()
        assert (body["status"], body["mark_id"]) == ("ok", 2)
        body = (await client.post("/v1/select-mark", json={
            "query": truth.query, "parsed": truth.parsed(), "image": {"frame": frame, "image": no_target},
            "marks": no_marks})).json()
        assert (body["status"], body["mark_id"]) == ("ok", None)


async def test_wrong_answer_modes_flip_yes_no_and_change_ids(scene_root: Path, truth: Truth) -> None:
    sim = SimVLMSettings(profile="perfect", data_dir=scene_root, wrong_yes_no_rate=1.0, wrong_mark_rate=1.0)
    frame = next(f.index for f in truth.scene.frames if truth.shows(f.index) and len(_others(truth, f.index, 2)) == 2)
    ref, marks = _marked_image(truth, frame, [*_others(truth, frame, 2), truth.target["id"]])
    async with proxy_with_sim(scene_root, sim=sim) as (client, _):
        request = {"query": truth.query, "parsed": truth.parsed(), "frames": truth.frames()[:6]}
        results = (await client.post("/v1/scene-filter", json=request)).json()["results"]
        assert [r["answer"] for r in results] == [not truth.shows(r["frame"]) for r in results]
        body = (await client.post("/v1/select-mark", json={
            "query": truth.query, "parsed": truth.parsed(), "image": {"frame": frame, "image": ref},
            "marks": marks})).json()
        assert body["status"] == "ok" and body["mark_id"] != 2


async def test_score_noise_is_deterministic_per_request(scene_root: Path, truth: Truth) -> None:
    sim = SimVLMSettings(profile="perfect", data_dir=scene_root, score_noise=1.0, seed=3)
    request = {"query": truth.query, "parsed": truth.parsed(), "frames": truth.frames()}
    async with proxy_with_sim(scene_root, sim=sim) as (client, _):
        first = (await client.post("/v1/score", json=request)).json()["results"]
        second = (await client.post("/v1/score", json=request)).json()["results"]
    assert first == second
    present = [r["score"] for r in first if truth.shows(r["frame"])]
    assert all(0.1 <= s <= 5.0 for s in present)


async def test_endpoints_over_a_real_socket(scene_root: Path, truth: Truth, live_sim: Any) -> None:
    server = live_sim(SimVLMSettings(profile="perfect", data_dir=scene_root))
    async with proxy_over_socket(scene_root, server.url) as client:
        request = {"query": truth.query, "parsed": truth.parsed(), "frames": truth.frames()}
        results = (await client.post("/v1/scene-filter", json=request)).json()["results"]
        assert [r["answer"] for r in results] == [truth.shows(f["frame"]) for f in truth.frames()]
        parsed = (await client.post("/v1/parse-query", json={"query": truth.query})).json()
        assert parsed["parsed"]["target_class"] == truth.target["label"]
