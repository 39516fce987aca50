"""A small synthetic scan to corrupt in many ways (copied fresh into each test's data root)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.utils.synthetic import cached_scene_folder

SMALL = "small_scan"


@pytest.fixture(scope="session")
def small_scan_src() -> Path:
    return cached_scene_folder(SMALL, seed=5, num_frames=6)


@pytest.fixture
def small_scan(data_root: Path, small_scan_src: Path) -> Path:
    """`scenes/small_scan/` under a fresh data root: 6 frames, TAB layout, gt/."""
    dst = data_root / "scenes" / SMALL
    shutil.copytree(small_scan_src, dst)
    return dst
