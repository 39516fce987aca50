"""The three readers: what they load, and the distinct error code of each kind of broken input."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tab_scenes.errors import SceneReadError
from tab_scenes.readers import read_scene, subsample_indices

SCENE = "scenes/small_scan"


def _code(data_root: Path, folder: str, **kw: object) -> str:
    with pytest.raises(SceneReadError) as err:
        read_scene(data_root, folder, **kw)
    return err.value.code


def test_tab_layout_reads_intrinsics_alignment_and_gt(data_root: Path, small_scan: Path) -> None:
    scene = read_scene(data_root, SCENE)
    assert scene.layout == "tab" and len(scene.frames) == 6 and len(scene.valid_frames) == 6
    assert (scene.color_intrinsics.width, scene.color_intrinsics.height) == (1296, 968)
    assert (scene.depth_intrinsics.width, scene.depth_intrinsics.height) == (640, 480)
    assert scene.depth_intrinsics.fx == pytest.approx(577.870605)
    assert not np.allclose(scene.axis_alignment, np.eye(4))
    assert scene.ground_truth == f"{SCENE}/gt"
    assert scene.frames[3].color == f"{SCENE}/00003.jpg"
    gt = json.loads((small_scan / "gt" / "objects.json").read_text())
    lo, hi = np.array(scene.bounds.min), np.array(scene.bounds.max)
    floor = next(o for o in gt["objects"] if o["label"] == "floor")
    assert lo[2] < 0.05 and hi[2] > 1.4
    assert np.all(np.abs(np.array(floor["center"][:2])) < 0.01)


def test_subsampling_is_even_and_keeps_ends() -> None:
    assert subsample_indices(300, 30)[0] == 0 and subsample_indices(300, 30)[-1] == 299
    assert len(subsample_indices(300, 30)) == 30
    assert np.ptp(np.diff(subsample_indices(300, 30))) <= 1
    assert subsample_indices(5, 10) == [0, 1, 2, 3, 4]


def test_max_frames_keeps_source_names(data_root: Path, small_scan: Path) -> None:
    scene = read_scene(data_root, SCENE, max_frames=3)
    assert [f.name for f in scene.frames] == ["00000", "00002", "00005"]
    assert [f.index for f in scene.frames] == [0, 1, 2]


def _to_sensreader(src: Path, dst: Path) -> None:
    for sub in ("color", "depth", "pose", "intrinsic"):
        (dst / sub).mkdir(parents=True)
    for jpg in sorted(src.glob("[0-9]*.jpg")):
        i = int(jpg.stem)
        shutil.copy(jpg, dst / "color" / f"{i}.jpg")
        shutil.copy(src / f"{jpg.stem}.png", dst / "depth" / f"{i}.png")
        shutil.copy(src / f"{jpg.stem}.txt", dst / "pose" / f"{i}.txt")
    meta = dict(line.split(" = ", 1) for line in (src / f"{src.name}.txt").read_text().splitlines())
    k_depth = (f"{meta['fx_depth']} 0 {meta['mx_depth']} 0\n0 {meta['fy_depth']} {meta['my_depth']} 0\n"
               "0 0 1 0\n0 0 0 1\n")
    shutil.copy(src / "intrinsic.txt", dst / "intrinsic" / "intrinsic_color.txt")
    (dst / "intrinsic" / "intrinsic_depth.txt").write_text(k_depth)
    for name in ("extrinsic_color.txt", "extrinsic_depth.txt"):
        np.savetxt(dst / "intrinsic" / name, np.eye(4))
    shutil.copy(src / f"{src.name}.txt", dst / f"{dst.name}.txt")


def test_sensreader_export_matches_tab_reading(data_root: Path, small_scan: Path) -> None:
    _to_sensreader(small_scan, data_root / "scenes" / "sr")
    tab, sr = read_scene(data_root, SCENE), read_scene(data_root, "scenes/sr")
    assert sr.layout == "sensreader" and sr.color_to_depth is None
    assert sr.depth_intrinsics == tab.depth_intrinsics and sr.color_intrinsics == tab.color_intrinsics
    assert np.allclose(sr.axis_alignment, tab.axis_alignment)
    assert all(np.allclose(a.pose_c2w, b.pose_c2w) for a, b in zip(sr.frames, tab.frames, strict=True))


def _manifest(src: Path, *, w2c: bool, per_frame: bool) -> dict:
    tab_k = np.loadtxt(src / "intrinsic.txt")
    color = {"fx": tab_k[0, 0], "fy": tab_k[1, 1], "cx": tab_k[0, 2], "cy": tab_k[1, 2], "width": 1296, "height": 968}
    depth = {"fx": 577.870605, "fy": 577.870605, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}
    meta = dict(line.split(" = ", 1) for line in (src / f"{src.name}.txt").read_text().splitlines())
    frames = []
    for jpg in sorted(src.glob("[0-9]*.jpg")):
        pose = np.loadtxt(src / f"{jpg.stem}.txt")
        f = {"color": jpg.name, "depth": f"{jpg.stem}.png", "pose": (np.linalg.inv(pose) if w2c else pose).tolist()}
        if per_frame:
            f |= {"color_intrinsics": color, "depth_intrinsics": depth}
        frames.append(f)
    out = {"version": 1, "depth_scale": 1000, "pose_convention": "w2c" if w2c else "c2w",
           "axis_alignment": np.array(meta["axisAlignment"].split(), float).reshape(4, 4).tolist(), "frames": frames}
    return out if per_frame else out | {"color_intrinsics": color, "depth_intrinsics": depth}


@pytest.mark.parametrize(("w2c", "per_frame"), [(True, False), (False, True)])
def test_manifest_reads_w2c_and_per_frame_intrinsics(data_root: Path, small_scan: Path, w2c: bool,
                                                      per_frame: bool) -> None:
    tab = read_scene(data_root, SCENE)
    (small_scan / "scene.json").write_text(json.dumps(_manifest(small_scan, w2c=w2c, per_frame=per_frame)))
    (small_scan / f"{small_scan.name}.txt").unlink()
    man = read_scene(data_root, SCENE)
    assert man.layout == "manifest" and man.depth_intrinsics == tab.depth_intrinsics
    assert all(f.depth_intrinsics is None for f in man.frames)
    assert all(np.allclose(a.pose_c2w, b.pose_c2w, atol=1e-5) for a, b in zip(man.frames, tab.frames, strict=True))
    assert np.allclose(man.axis_alignment, tab.axis_alignment)


def test_missing_folder_and_escaping_refs(data_root: Path, small_scan: Path, tmp_path: Path) -> None:
    assert _code(data_root, "scenes/nope") == "scene_folder_not_found"
    assert _code(data_root, "../etc") == "invalid_path"
    assert _code(data_root, "/etc") == "invalid_path"
    outside = tmp_path / "outside"
    outside.mkdir()
    os.symlink(outside, data_root / "scenes" / "link")
    assert _code(data_root, "scenes/link") == "invalid_path"
    assert _code(data_root, SCENE, metadata="../x.txt") == "invalid_path"


def test_unknown_layout_and_bad_scene_id(data_root: Path, small_scan: Path) -> None:
    (data_root / "scenes" / "junk").mkdir()
    (data_root / "scenes" / "junk" / "readme.md").write_text("hi")
    assert _code(data_root, "scenes/junk") == "unknown_layout"
    assert _code(data_root, SCENE, layout="ply") == "unknown_layout"
    assert _code(data_root, SCENE, scene_id="bad id!") == "scene_id_invalid"


def test_metadata_missing_and_invalid(data_root: Path, small_scan: Path) -> None:
    meta = small_scan / f"{small_scan.name}.txt"
    text = meta.read_text()
    meta.unlink()
    assert _code(data_root, SCENE) == "metadata_missing"
    meta.write_text("no key value lines here")
    assert _code(data_root, SCENE) == "metadata_invalid"
    meta.write_text(text.replace("fx_depth", "fx_dpth"))
    assert _code(data_root, SCENE) == "metadata_invalid"
    meta.write_text(text.replace("axisAlignment = ", "axisAlignment = 1 2 "))
    assert _code(data_root, SCENE) == "metadata_invalid"


def test_frame_count_mismatch(data_root: Path, small_scan: Path) -> None:
    (small_scan / "00004.png").unlink()
    assert _code(data_root, SCENE) == "frame_count_mismatch"


def test_manifest_invalid(data_root: Path, small_scan: Path) -> None:
    (small_scan / "scene.json").write_text("{not json")
    assert _code(data_root, SCENE) == "manifest_invalid"
    (small_scan / "scene.json").write_text(json.dumps({"frames": [{"color": "00000.jpg", "depth": "00000.png",
                                                                   "pose": np.eye(4).tolist()}]}))
    assert _code(data_root, SCENE) == "manifest_invalid"
    bad = _manifest(small_scan, w2c=False, per_frame=False)
    bad["frames"][0]["color"] = "../../../etc/passwd"
    (small_scan / "scene.json").write_text(json.dumps(bad))
    assert _code(data_root, SCENE) == "manifest_invalid"


def test_bad_frames_are_marked_with_reasons(data_root: Path, small_scan: Path) -> None:
    (small_scan / "00000.txt").write_text("-inf " * 16)
    (small_scan / "00001.txt").write_text(" ".join(["0"] * 15 + ["1"]))
    cv2.imwrite(str(small_scan / "00002.png"), np.full((480, 640), 7, np.uint8))
    cv2.imwrite(str(small_scan / "00003.png"), np.zeros((480, 640), np.uint16))
    (small_scan / "00004.jpg").write_bytes(b"not a jpeg")
    scene = read_scene(data_root, SCENE)
    reasons = [f.invalid_reason for f in scene.frames]
    assert reasons[0] == "pose has non-finite values"
    assert reasons[1] == "pose is singular"
    assert reasons[2] is not None and "uint16" in reasons[2]
    assert reasons[3] == "depth image is empty (all zero)"
    assert reasons[4] == "colour image unreadable"
    assert [f.valid for f in scene.frames] == [False] * 5 + [True]


def test_no_valid_frames(data_root: Path, small_scan: Path) -> None:
    for pose in small_scan.glob("[0-9]*.txt"):
        pose.write_text("nan " * 16)
    assert _code(data_root, SCENE) == "no_valid_frames"


def test_ground_truth_ref_must_hold_objects(data_root: Path, small_scan: Path) -> None:
    (data_root / "empty").mkdir()
    assert _code(data_root, SCENE, ground_truth="empty") == "ground_truth_invalid"
    assert read_scene(data_root, SCENE, ground_truth=f"{SCENE}/gt").ground_truth == f"{SCENE}/gt"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=300))
def test_any_metadata_text_is_read_or_rejected_with_a_code(data_root: Path, small_scan: Path, text: str) -> None:
    (small_scan / f"{small_scan.name}.txt").write_text(text)
    try:
        read_scene(data_root, SCENE, max_frames=1)
    except SceneReadError as err:
        assert err.code in {"metadata_invalid", "metadata_missing", "intrinsics_invalid"}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=st.recursive(st.none() | st.booleans() | st.floats() | st.text(max_size=8),
                        lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=8), c, max_size=3)))
def test_any_manifest_json_is_rejected_with_a_code(data_root: Path, small_scan: Path, doc: object) -> None:
    (small_scan / "scene.json").write_text(json.dumps(doc))
    with pytest.raises(SceneReadError) as err:
        read_scene(data_root, SCENE)
    assert err.value.code in {"manifest_invalid", "no_valid_frames"}
