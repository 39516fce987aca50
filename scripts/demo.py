"""`make demo`: ground one multiple-instance query on a synthetic 300-frame scene over the public agent API.

Makes (or reuses) the scene under TAB_DATA_DIR (default var/data), starts the local stack with scripts/devstack.py
(SIMULATED models: the oracle segmenter and the simulated VLM), registers the scene, posts the query, follows the
job's SSE stream with a progress bar, prints the box, its IoU against the ground truth and the accounting, and
stops every process it started (also on Ctrl-C or an error). The last stdout line is one JSON object.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from tab_client import ApiError, Client, Job
from tab_eval.metrics import iou_3d
from tab_eval.stack import REPO, devstack_module
from tab_schemas.agent import JobEvent, JobPublic
from tab_schemas.groundtruth import GroundTruth, ReferringQuery
from tab_sim.generate import generate_scene
from tab_sim.sensor import SensorConfig

SCENE_ID = "demo_synth300"
SEED = 7
NUM_FRAMES = 300
REAL_MODELS = """To point the system at real models instead of the simulators:
  TAB_VISION_BACKENDS=sam3,sam3_tracker,groundingdino   (vision service; weights under the model cache)
  TAB_VLM_BASE_URL=http://<openai-compatible-server>/v1 TAB_VLM_MODEL=<model name>   (vlm-proxy)
and start the services without the simulated VLM (see README: configuration)."""

console = Console(stderr=True)


def ensure_scene(data_dir: Path) -> Path:
    """The synthetic scene folder under the data root, generated once (clean sensor, deterministic seed)."""
    folder = data_dir / "scenes" / SCENE_ID
    if not (folder / "gt" / "queries.json").is_file():
        console.print(f"generating synthetic scene {SCENE_ID} ({NUM_FRAMES} frames) under {folder} ...")
        generate_scene(folder.parent, SCENE_ID, seed=SEED, num_frames=NUM_FRAMES, sensor=SensorConfig.clean(),
                       progress=True)
    return folder


def pick_query(folder: Path) -> ReferringQuery:
    """The first query whose target shares its class with another object (a multiple-instance query)."""
    queries = [ReferringQuery.model_validate(q) for q in json.loads((folder / "gt" / "queries.json").read_text())]
    return next((q for q in queries if not q.unique), queries[0])


def verdict(iou: float, box: list[float], target_id: int, gt: GroundTruth) -> str:
    """A hit at the benchmarks' 0.5, or what the box is instead: the simulated models err like models, and a miss
    on this one query is one draw of what `make ablation` measures over 120."""
    if iou >= 0.5:
        return "[green]hit[/] at IoU 0.5, the benchmarks' stricter threshold"
    others = [(iou_3d(box, [*o.center, *o.size]), o) for o in gt.objects if o.id != target_id and not o.structural]
    best, other = max(others, key=lambda p: p[0], default=(0.0, None))
    what = (f"the box is another object's, {other.label} {other.id} (IoU {best:.2f} with it)" if other and best >= 0.25
            else "the box misses the target's extent")
    return (f"[yellow]missed[/] at IoU 0.5: {what}. The simulated models err like models; `make ablation` measures "
            "how often over 120 queries (README, Ablation), and the trace below shows each judgment.")


def follow(job: Job) -> JobPublic:
    """Show the job's progress from its event stream (the client resumes a dropped stream with Last-Event-ID, and
    polls if it cannot); returns the finished job."""
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=console) as bar:
        task = bar.add_task("queued", total=1.0)

        def update(event: JobEvent) -> None:
            if event.type == "progress":
                bar.update(task, description=str(event.stage), completed=float(event.data["progress"]))

        return job.wait(on_event=update)


def main() -> int:
    data_dir = Path(os.environ.get("TAB_DATA_DIR", REPO / "var" / "data")).resolve()
    start = time.perf_counter()
    folder = ensure_scene(data_dir)
    query = pick_query(folder)
    gt = GroundTruth.model_validate_json((folder / "gt" / "objects.json").read_text())
    target = next(o for o in gt.objects if o.id == query.object_id)
    console.print("[bold yellow]Models are SIMULATED[/]: the segmenter simulator (vision backend 'oracle') and the "
                  "simulated VLM (tab_sim.vlm) perceive only the frames they are shown and err like models "
                  "(docs/simulators.md).")
    # its own state folder and free ports (TAB_DEV_<NAME>_PORT pins one), so a running `make up` is left alone
    devstack = devstack_module()
    ports = {name: int(os.environ.get(f"TAB_DEV_{name.upper()}_PORT") or devstack.free_port())
             for name in devstack.DEFAULT_PORTS}
    stack = devstack.DevStack(REPO / "var" / "demo-stack", data_dir, ports)
    console.print("starting the stack (redis, simulated VLM, vision, geometry, vlm-proxy, agent api + worker) ...")
    try:
        stack.start()
        with Client(stack.urls["agent"], timeout=60) as client:
            try:
                client.register_scene(server_path=f"scenes/{SCENE_ID}", scene_id=SCENE_ID)
            except ApiError as exc:
                if exc.status != 409:
                    raise
            console.print(f"query ({'unique' if query.unique else 'multiple instances'}): {query.description!r}")
            submitted = client.ground(SCENE_ID, query.description)
            job_id = submitted.job_id
            console.print(f"watch it in a browser while the demo runs: {client.viewer_url(job_id)}")
            job = follow(submitted)
    finally:
        stack.stop()
        console.print("stack stopped")
    if job.result is None:
        console.print(f"[red]job {job_id} {job.status}: {job.error}")
        print(json.dumps({"job_id": job_id, "status": str(job.status), "iou": None, "vlm_calls": None,
                          "vision_frames": None, "wall_s": round(time.perf_counter() - start, 2)}))
        return 1
    res = job.result
    iou = iou_3d(res.aabb.as_list(), [*target.center, *target.size])
    acc = res.accounting
    vision_frames = acc.vision.frames - acc.vision.cache_hits
    console.print(f"box [cx,cy,cz,dx,dy,dz]: {[round(v, 3) for v in res.aabb.as_list()]}")
    console.print(f"ground truth:            {[round(v, 3) for v in [*target.center, *target.size]]}")
    console.print(f"IoU vs ground truth: {iou:.3f}   reference frame {res.reference_frame}, mark {res.mark_id}, "
                  f"STE frames {len(res.ste_frames)}, MGE frames {len(res.mge_frames)}")
    console.print(verdict(iou, res.aabb.as_list(), target.id, gt))
    console.print(f"accounting: {acc.vlm.model_calls} VLM calls ({acc.vlm.images} images, "
                  f"{acc.vlm.prompt_tokens + acc.vlm.completion_tokens} tokens), {vision_frames} segmented "
                  f"frame-prompt pairs, {acc.critical_path_rounds} sequential model rounds; job wall {res.wall_s} s")
    for name in ("box_views", "target_ply", "reference_view", "trace"):
        if name in res.artifacts:
            console.print(f"{name:15s} {data_dir / res.artifacts[name]}")

    console.print(REAL_MODELS)
    print(json.dumps({"job_id": job_id, "scene_id": SCENE_ID, "query": query.description, "iou": round(iou, 4),
                      "vlm_calls": acc.vlm.model_calls, "vision_frames": vision_frames,
                      "wall_s": round(time.perf_counter() - start, 2), "job_wall_s": res.wall_s,
                      "box": [round(v, 4) for v in res.aabb.as_list()]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
