"""The simulated VLM judges only what it is shown: no stored queries, evidence from the shown frame, any wording.

The test itself reads the ground truth (to pick frames and to know the answer); the judge under test never does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from tab_scenes.groundtruth import load_ground_truth, load_queries
from tab_schemas.groundtruth import GroundTruth, ReferringQuery
from tab_schemas.scene import SceneModel
from tab_sim.queries import surface_form
from tab_sim.sensor import SensorConfig
from tab_sim.vlm.config import SimVLMSettings
from tab_sim.vlm.judge import Judge
from tab_sim.vlm.knowledge import SimKnowledge
from tab_sim.vlm.reading import ReadRequest, ShownImage
from tests.utils.synthetic import (
    CLEAN_FRAMES,
    CLEAN_SEED,
    NOISY_FRAMES,
    NOISY_SEED,
    SYNTH_CLEAN,
    SYNTH_NOISY,
    register_synthetic_scene,
)

#: Seeds of the judge's draws for the trial-based tests (each seed is one "run" of the simulated VLM).
TRIALS = 200


@dataclass
class Scene:
    root: Path
    model: SceneModel
    gt: GroundTruth
    queries: list[ReferringQuery]
    knowledge: SimKnowledge

    def image(self, frame: int) -> np.ndarray:
        return cv2.cvtColor(cv2.imread(str(self.root / self.model.frames[frame].color)), cv2.COLOR_BGR2RGB)

    def pixels(self, frame: int) -> dict[int, int]:
        """Ground-truth pixel count of each object in the frame (the test's knowledge, not the judge's)."""
        return {oid: v.pixels for oid, v in self.knowledge.views(self.model.scene_id, frame).items()}

    def label(self, oid: int) -> str:
        return next(o.label for o in self.gt.objects if o.id == oid)


def _scenes(root: Path) -> list[Scene]:
    knowledge = SimKnowledge(root)
    out = []
    for model in knowledge.scenes():
        gt = load_ground_truth(root, model)
        out.append(Scene(root, model, gt, load_queries(root, model), knowledge))
    return out


@pytest.fixture(scope="module")
def scenes(synthetic_root: Path) -> list[Scene]:
    return _scenes(synthetic_root)


def _marks(scene: Scene, frame: int, ids: list[int]) -> dict[int, list[float]]:
    views = scene.knowledge.views(scene.model.scene_id, frame)
    return {m: list(views[oid].box_xyxy) for m, oid in enumerate(ids)}


def _select(judge: Judge, scene: Scene, frame: int, query: str, ids: list[int]) -> int:
    marks = _marks(scene, frame, ids)
    size = (scene.model.color_intrinsics.width, scene.model.color_intrinsics.height)
    req = ReadRequest(kind="select_mark", text="", images=[ShownImage(scene.image(frame))], query=query,
                      marks=marks, shown_size=size)
    return int(judge.answer(req).value)


def _requests(scene: Scene, query: str, frames: list[int]) -> list[ReadRequest]:
    """One request of every kind about `query` on `frames` (marks: every non-structural visible object)."""
    reqs = [ReadRequest(kind="parse_query", text="", query=query)]
    size = (scene.model.color_intrinsics.width, scene.model.color_intrinsics.height)
    for f in frames:
        image = ShownImage(scene.image(f))
        reqs += [ReadRequest(kind="scene_filter", text="", images=[image], query=query),
                 ReadRequest(kind="score", text="", images=[image], query=query)]
        ids = [o for o in sorted(scene.pixels(f)) if not next(x for x in scene.gt.objects if x.id == o).structural]
        if len(ids) >= 2:
            reqs.append(ReadRequest(kind="select_mark", text="", images=[image], query=query,
                                    marks=_marks(scene, f, ids), shown_size=size))
    boxed = [f for f in frames if scene.queries and scene.queries[0].object_id in scene.pixels(f)]
    if len(boxed) >= 2:
        oid = scene.queries[0].object_id
        box = list(scene.knowledge.views(scene.model.scene_id, boxed[0])[oid].box_xyxy)
        reqs.append(ReadRequest(kind="verify_track", text="", query=query,
                                images=[ShownImage(scene.image(boxed[0]), box), ShownImage(scene.image(boxed[-1]))]))
    return reqs


def _answers(judge: Judge, reqs: list[ReadRequest]) -> list[str]:
    return [judge.answer(r).render() for r in reqs]


def test_answers_are_the_same_with_the_stored_query_files_removed(tmp_path: Path) -> None:
    root = tmp_path / "data"
    register_synthetic_scene(root, SYNTH_CLEAN, seed=CLEAN_SEED, num_frames=CLEAN_FRAMES, sensor=SensorConfig.clean())
    register_synthetic_scene(root, SYNTH_NOISY, seed=NOISY_SEED, num_frames=NOISY_FRAMES, sensor=SensorConfig.noisy())
    asked = []
    for scene in _scenes(root):
        for q in scene.queries[:6]:
            asked += _requests(scene, q.description, [f.index for f in scene.model.frames[::12]])
    before = _answers(Judge(SimKnowledge(root), SimVLMSettings(data_dir=root)), asked)
    for sid in (SYNTH_CLEAN, SYNTH_NOISY):
        gt_dir = root / "scenes" / sid / "gt"
        (gt_dir / "queries.json").unlink()
        (gt_dir / "visible.json").unlink()
    after = _answers(Judge(SimKnowledge(root), SimVLMSettings(data_dir=root)), asked)
    assert len(asked) > 50
    assert after == before


def _relational_cases(scenes: list[Scene]) -> list[tuple[Scene, ReferringQuery, list[int], list[int]]]:
    """(scene, multiple query with one anchor, frames showing target + a distractor without the anchor, with it)."""
    cases = []
    for scene in scenes:
        for q in scene.queries:
            if q.unique or q.relation not in ("closest to", "next to") or len(q.anchor_ids) != 1:
                continue
            colour = q.attributes[0] if q.attributes and q.attributes[0] in q.target_class.split() else None
            same = {o.id for o in scene.gt.objects if o.label == scene.label(q.object_id)
                    and colour in (None, o.attributes.get("color"))} - {q.object_id}
            hidden, shown = [], []
            for f in (fr.index for fr in scene.model.frames):
                px = scene.pixels(f)
                if px.get(q.object_id, 0) < 8000 or not any(px.get(o, 0) >= 8000 for o in same):
                    continue
                (shown if px.get(q.anchor_ids[0], 0) >= 8000 else hidden if q.anchor_ids[0] not in px else []).append(f)
            if hidden or shown:
                cases.append((scene, q, hidden, shown))
    return cases


def _plausible(scene: Scene, q: ReferringQuery, frame: int) -> list[int]:
    """Visible objects the query's words fit without its relation: its class, and its colour if it names one."""
    colour = q.attributes[0] if q.attributes and q.attributes[0] in q.target_class.split() else None
    return sorted(o for o in scene.pixels(frame) if scene.label(o) == scene.label(q.object_id)
                  and colour in (None, next(x for x in scene.gt.objects if x.id == o).attributes.get("color")))


def test_without_the_anchor_in_view_the_mark_is_a_guess_and_with_it_nearly_always_right(scenes: list[Scene]) -> None:
    cases = _relational_cases(scenes)
    blind = [(s, q, h) for s, q, h, _ in cases if h]
    seeing = [(s, q, v) for s, q, _, v in cases if v]
    assert blind and seeing, "the synthetic scenes lack a relational query with both kinds of frames"
    # anchor not visible: over many seeds the target's mark is picked about as often as chance (1 / same-class marks)
    scene, q, frames = blind[0]
    frame = frames[0]
    same = _plausible(scene, q, frame)
    picks = sum(_select(Judge(scene.knowledge, SimVLMSettings(data_dir=scene.root, seed=s)), scene, frame,
                        q.description, same) == same.index(q.object_id) for s in range(TRIALS))
    chance = 1 / len(same)
    assert picks / TRIALS <= chance + 3 * np.sqrt(chance * (1 - chance) / TRIALS), (picks, len(same))
    # target and anchor both clearly visible: nearly always the target
    scene, q, frames = seeing[0]
    frame = frames[0]
    same = _plausible(scene, q, frame)
    picks = sum(_select(Judge(scene.knowledge, SimVLMSettings(data_dir=scene.root, seed=s)), scene, frame,
                        q.description, same) == same.index(q.object_id) for s in range(TRIALS))
    assert picks / TRIALS >= 0.9, (picks, q.description)


def test_a_paraphrase_gets_the_same_answers_as_the_original(scenes: list[Scene]) -> None:
    checked = 0
    for scene in scenes:
        frames = [f.index for f in scene.model.frames[::10]]
        for k, q in enumerate(scene.queries[:8]):
            rng = np.random.default_rng(100 + k)
            forms = {q.description, surface_form(scene.gt, q, rng), surface_form(scene.gt, q, rng),
                     q.description.replace("The ", "That ", 1)}
            judge = Judge(scene.knowledge, SimVLMSettings(data_dir=scene.root))
            answers = {tuple(_answers(judge, _requests(scene, text, frames))) for text in forms}
            assert len(forms) >= 2 and len(answers) == 1, forms
            checked += 1
    assert checked >= 10


def test_left_and_right_are_judged_from_the_shown_camera(scenes: list[Scene]) -> None:
    """With one same-class instance on each side of the anchor *in the image*, "left of" picks the one on the image's
    left and "right of" the other, whatever the query's author meant: a view from the other side flips them."""
    for scene in scenes:
        counts: dict[str, int] = {}
        for o in scene.gt.objects:
            counts[o.label] = counts.get(o.label, 0) + 1
        for f in (fr.index for fr in scene.model.frames):
            views = scene.knowledge.views(scene.model.scene_id, f)
            for av in views.values():
                if av.object.structural or counts[av.object.label] != 1 or av.pixels < 5000:
                    continue
                au = av.center_uv[0]
                for label in {v.object.label for v in views.values() if counts[v.object.label] >= 2}:
                    near = [o for o, v in views.items() if v.object.label == label and v.pixels >= 5000
                            and abs(v.center_uv[0] - au) > 150
                            and float(np.linalg.norm(np.subtract(v.object.center, av.object.center))) < 1.8]
                    lefts = [o for o in near if views[o].center_uv[0] < au]
                    rights = [o for o in near if views[o].center_uv[0] > au]
                    if len(lefts) != 1 or len(rights) != 1:
                        continue
                    same = [lefts[0], rights[0]]
                    judge = Judge(scene.knowledge, SimVLMSettings(profile="perfect", data_dir=scene.root))
                    for side, want in (("left", 0), ("right", 1)):
                        text = f"The {label} to the {side} of the {av.object.label}."
                        assert _select(judge, scene, f, text, same) == want, (text, f)
                    return
    pytest.fail("no frame with a same-class instance on each side of a uniquely named anchor")
