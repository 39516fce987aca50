"""Query-set and GT loaders on the real 250-query subsets: the split counts recomputed from the
authors' result files (docs/reference-code.md#evaluation)."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from tab_eval import datasets, metrics
from tab_eval.records import ResultRecord, ResultsWriter, read_results


@pytest.fixture(scope="module")
def gt250(shared_data: Path) -> datasets.GTIndex:
    return datasets.load_gt([shared_data / "vg250_subsets" / "gt_objects_250scenes.json"])


def test_scanrefer_250_unique_counts_by_both_rules(shared_data: Path, gt250: datasets.GTIndex) -> None:
    queries = datasets.fill_tags(
        datasets.load_queries(shared_data / "vg250_subsets/vlm_grounder_scanrefer_250.csv"), gt250
    )
    assert len(queries) == 250 and len({q.scene_id for q in queries}) == 115
    assert Counter(q.type_scanrefer for q in queries)["unique"] == 47  # official rule (is_unique_scanrefer)
    assert Counter(q.type_raw for q in queries)["unique"] == 92  # TAB's raw-label count


def test_nr3d_250_easy_and_view_dependent_counts(shared_data: Path, gt250: datasets.GTIndex) -> None:
    path = shared_data / "vg250_subsets/vlm_grounder_nr3d_250.csv"
    queries = datasets.load_queries(path)
    assert Counter(q.easy_or_hard for q in queries) == {"easy": 136, "hard": 114}
    assert Counter(q.dep_or_indep for q in queries) == {"dep": 96, "indep": 154}
    # the same split recomputed by the ReferIt3D rules from GT labels and the utterance's tokens
    for q in queries:
        scene = gt250[q.scene_id]
        assert metrics.is_easy(scene.count_label(scene.labels[q.object_id])) == (q.easy_or_hard == "easy")
        assert metrics.is_view_dependent(metrics.tokenize(q.description)) == (q.dep_or_indep == "dep")
    seq = datasets.load_queries(shared_data / "vg250_subsets/seqvlm_nr3d_250.json")
    assert all(q.benchmark == "nr3d" for q in seq) and Counter(q.easy_or_hard for q in seq)["easy"] == 136


def test_gt_formats_agree_on_scene0050(shared_data: Path, gt250: datasets.GTIndex) -> None:
    gt_dir = shared_data / "scannet-gt/scene0050_00"
    aabb = datasets.load_gt([gt_dir / "objects_gt_aabb.json"])["scene0050_00"]
    npy = datasets.load_gt([gt_dir / "scene0050_00_aligned_bbox.npy"])["scene0050_00"]
    assert len(aabb.labels) == 36 and "wall" in aabb.labels and not npy.has_structural
    for i in range(len(npy.boxes)):
        if np.isfinite(npy.boxes[i]).all():
            np.testing.assert_allclose(npy.boxes[i], aabb.boxes[i], atol=1e-4)
    queries = datasets.load_queries(shared_data / "language/scene0050_00/scanrefer_val_scene0050_00.json")
    assert len(queries) == 94 and all(q.benchmark == "scanrefer" for q in queries)
    datasets.fill_tags(queries, {"scene0050_00": aabb})
    assert all(q.type_raw is not None and q.easy_or_hard is not None for q in queries)


def test_reference_results_file_and_torn_jsonl(tmp_path: Path) -> None:
    row = {
        "scene_id": "s",
        "object_id": "4",
        "query": "q",
        "type": "unique",
        "easy_or_hard": "easy",
        "dep_or_indep": "dep",
        "gt_bbox": [0, 0, 0, 1, 1, 1],
        "pred_bbox": "N/A",
        "iou": 0,
        "matched_iou": 0,
    }
    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps([row]))
    (r,) = read_results(ref)
    assert r.object_id == 4 and not r.has_box and r.matched_iou == 0 and not r.model_extra
    jl = tmp_path / "ours.jsonl"
    writer = ResultsWriter(jl)
    writer.write(ResultRecord.model_validate({**row, "query_id": "a"}))
    writer.close()
    with jl.open("a") as fh:
        fh.write('{"scene_id": "s", "obj')  # an interrupted write
    assert [x.query_id for x in read_results(jl)] == ["a"]
    writer = ResultsWriter(jl)  # reopening drops the torn tail
    writer.write(ResultRecord.model_validate({**row, "query_id": "b"}))
    writer.close()
    assert [x.query_id for x in read_results(jl)] == ["a", "b"]


def test_official_rule_from_scannet_label_map(tmp_path: Path) -> None:
    header = "id\traw_category\tcategory\tcount\tnyu40id\teigen13id\teigen13class\tnyu40class\n"
    rows = ["1\tchair\tchair\t1\t5\t1\tc\tchair", "2\toffice chair\tchair\t1\t5\t1\tc\tchair",
            "3\tfridge\tfridge\t1\t24\t1\tc\trefridgerator", "4\twall\twall\t1\t1\t1\tc\twall"]  # fmt: skip
    tsv = tmp_path / "labels.tsv"
    tsv.write_text(header + "\n".join(rows) + "\n")
    mapping = datasets.load_raw_to_nyu40(tsv)
    assert mapping["office chair"] == "chair"
    scene = datasets.SceneGT("s", ["wall", "chair", "office chair", "fridge"], np.zeros((4, 6)))
    queries = [datasets.EvalQuery(f"q{i}", "scanrefer", "s", i, scene.labels[i], "x") for i in (1, 2, 3)]
    datasets.fill_tags(queries, {"s": scene}, mapping)
    assert [q.type_raw for q in queries] == ["unique", "unique", "unique"]
    # chair and office chair share the 18-class 'chair'; NYU40's 'refridgerator' spelling makes a fridge
    # 'others' in ScanRefer's mapping, like the wall, but ScanRefer never annotates walls: the fridge is unique
    assert [q.type_scanrefer for q in queries] == ["multiple", "multiple", "unique"]


def test_official_rule_counts_the_objects_scanrefers_own_file_describes() -> None:
    scene = datasets.SceneGT("s", ["wall", "chair", "office chair", "fridge"], np.zeros((4, 6)))
    mapping = {"chair": "chair", "office chair": "chair", "fridge": "refridgerator", "wall": "wall"}
    described = [datasets.EvalQuery(f"a{i}", "scanrefer", "s", i, scene.labels[i], "x") for i in (1, 3)]
    annotated = datasets.annotated_objects(described)
    assert annotated == {"s": {1, 3}}
    queries = [datasets.EvalQuery("q", "scanrefer", "s", 1, "chair", "x")]
    datasets.fill_tags(queries, {"s": scene}, mapping, annotated)
    assert queries[0].type_scanrefer == "unique"  # the office chair is in the scene but never annotated
    datasets.fill_tags(fresh := [datasets.EvalQuery("q", "scanrefer", "s", 1, "chair", "x")], {"s": scene}, mapping)
    assert fresh[0].type_scanrefer == "multiple"
