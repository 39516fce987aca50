"""End to end: every process via scripts/devstack.py, a real Redis, a synthetic scene registered over HTTP,
a job submitted over HTTP, its SSE stream followed to the end, and the final state read back."""

from __future__ import annotations

import importlib.util
import json
import os
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tab_eval.stack import devstack_module

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    if importlib.util.find_spec("tab_agent.pipeline") is None or not hasattr(
        importlib.import_module("tab_agent.pipeline"), "run_grounding"
    ):
        pytest.skip("the grounding pipeline (tab_agent.pipeline.run_grounding) has not landed yet")
    devstack = devstack_module()

    root = tmp_path_factory.mktemp("stack")
    names = ("redis", "simvlm", "vision", "geometry", "vlm", "agent")
    stack = devstack.DevStack(root, root / "data", {n: devstack.free_port() for n in names})
    stack.start(timeout_s=120)
    yield stack
    pids = [e["pid"] for e in json.loads(stack.state_file.read_text()).values()]
    stack.stop()
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.killpg(pid, 0)


def test_register_ground_follow_events_and_read_result(stack: object) -> None:
    from tests.utils.synthetic import _copy_tree, cached_scene_folder

    agent = stack.urls["agent"]
    data_dir: Path = stack.data_dir
    _copy_tree(cached_scene_folder("e2e0000_00", seed=7, num_frames=40), data_dir / "scenes" / "e2e0000_00")
    query = json.loads((data_dir / "scenes" / "e2e0000_00" / "gt" / "queries.json").read_text())[0]["description"]
    with httpx.Client(base_url=agent, timeout=60) as client:
        registered = client.post("/v1/scenes", json={"path": "scenes/e2e0000_00"})
        assert registered.status_code == 201, registered.text
        accepted = client.post("/v1/ground", json={"scene_id": "e2e0000_00", "query": query})
        assert accepted.status_code == 202, accepted.text
        job_id = accepted.json()["job_id"]
        with client.stream("GET", f"/v1/jobs/{job_id}/events", timeout=120) as events:
            kinds = [line[len("event: "):] for line in events.iter_lines() if line.startswith("event: ")]
        job = client.get(f"/v1/jobs/{job_id}").json()
    assert kinds[0] == "status" and kinds[-1] == "status"
    assert job["status"] == "succeeded", job["error"]
    assert job["result"]["aabb"]["size"] and sum(job["accounting"]["by_kind"].values()) >= 3
