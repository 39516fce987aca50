"""`make chaos`: faults injected into a running stack mid-job; every job must end, none may be lost.

One private dev stack (scripts/devstack.py) in secure mode (service token, one API key), two vision replicas,
a synthetic scene registered over the API. Each scenario submits a few jobs, waits until one runs, injects its
fault, and waits for every job to end. Per scenario it counts jobs submitted, completed, failed cleanly (a
terminal `failed` or `cancelled` with an error code), lost (404 or not finished by the deadline: must be 0),
and the 5xx answers the client saw (503 with Retry-After is counted apart: it is the documented answer while
Redis is down). Then a longer schemathesis run against all four OpenAPI documents. The last line of output is
one JSON object.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import httpx

from tab_eval.stack import REPO, devstack_module
from tab_eval.synthetic import SceneSpec, ensure_scene
from tab_schemas.endpoints import API_PREFIX

log = logging.getLogger(__name__)

SCENE = SceneSpec("chaos0000_00", seed=21, num_frames=30, noisy=False)
TERMINAL = {"succeeded", "failed", "cancelled"}
DEFAULT_ROOT = REPO / "var" / "chaos"


@dataclass
class Tally:
    """What one scenario did to its jobs, as the client saw it."""

    submitted: int = 0
    completed: int = 0
    failed_cleanly: int = 0
    lost: int = 0
    five_xx: int = 0
    unavailable_503: int = 0
    seconds: float = 0.0
    errors: dict[str, int] = field(default_factory=dict)


class Observed:
    """An httpx client of the agent that counts the 5xx answers it receives."""

    def __init__(self, base_url: str, key: str) -> None:
        self.five_xx = 0
        self.unavailable = 0
        self.http = httpx.Client(base_url=base_url, timeout=60, headers={"Authorization": f"Bearer {key}"},
                                 event_hooks={"response": [self._count]})

    def _count(self, response: httpx.Response) -> None:
        if response.status_code == 503:
            self.unavailable += 1
        elif response.status_code >= 500:
            self.five_xx += 1

    def request(self, method: str, url: str, **kw: Any) -> httpx.Response | None:
        """The answer, or None when the agent could not be reached at all (counted by the caller's deadline)."""
        try:
            return self.http.request(method, url, **kw)
        except httpx.TransportError:
            return None


@dataclass
class ChaosStack:
    """The running stack: its DevStack (to signal and restart processes), the client, the second replica."""

    stack: Any
    client: Observed
    vision2: subprocess.Popen[bytes]
    queries: list[str]


def _queries(data_root: Path) -> list[str]:
    rows = json.loads((data_root / "scenes" / SCENE.scene_id / "gt" / "queries.json").read_text())
    return [r["description"] for r in rows][:8]


@contextmanager
def chaos_stack(root: Path, tool_timeout_s: float = 20.0, env: dict[str, str] | None = None) -> Iterator[ChaosStack]:
    """Start Redis, the simulators and every service (secure mode, two vision replicas); stop them after.

    `env` adds or overrides settings of every process (the load bench raises the worker concurrency and quota).
    """
    mod = devstack_module()
    data_root = root / "data"
    ensure_scene(data_root, SCENE)
    token, key = secrets.token_urlsafe(24), "tab_" + secrets.token_urlsafe(24)
    ports = {name: mod.free_port() for name in mod.DEFAULT_PORTS}
    vision2_port = mod.free_port()
    env = {
        **(env or {}),
        "TAB_SERVICE_TOKEN": token,
        "TAB_AGENT_API_KEYS": f"chaos:{hashlib.sha256(key.encode()).hexdigest()}",
        "TAB_AGENT_VISION_URLS": f"http://127.0.0.1:{ports['vision']},http://127.0.0.1:{vision2_port}",
        "TAB_AGENT_TOOL_TIMEOUT_S": str(tool_timeout_s),
        "TAB_AGENT_HEARTBEAT_S": (env or {}).get("TAB_AGENT_HEARTBEAT_S", "3"),
        "TAB_AGENT_SWEEP_INTERVAL_S": "1",
        "TAB_AGENT_REPLICA_BACKOFF_S": "0.5",
        # a VLM outage is retried (replica backoff, then job attempts); capped so a scenario ends in minutes
        "TAB_AGENT_REPLICA_BACKOFF_MAX_S": "5",
        "TAB_AGENT_WORKER_CONCURRENCY": (env or {}).get("TAB_AGENT_WORKER_CONCURRENCY", "4"),
    }
    run_dir = root / "run"
    stack = mod.DevStack(root=run_dir, data_dir=data_root, ports=ports, extra_env=env)
    vision2_env = {**stack.env(), "TAB_VISION_PORT": str(vision2_port)}
    (run_dir / "var" / "log").mkdir(parents=True, exist_ok=True)
    with (run_dir / "var" / "log" / "vision2.log").open("ab") as out:
        vision2 = subprocess.Popen([sys.executable, "-m", "tab_vision"], env=vision2_env, stdout=out, stderr=out,
                                   cwd=run_dir, start_new_session=True)
    try:
        stack.start(timeout_s=180)
        client = Observed(stack.urls["agent"], key)
        client.request("DELETE", f"{API_PREFIX}/scenes/{SCENE.scene_id}")
        answer = client.request("POST", f"{API_PREFIX}/scenes", json={"path": f"scenes/{SCENE.scene_id}"})
        if answer is None or answer.status_code != 201:
            raise RuntimeError(f"registering the chaos scene failed: {answer and answer.text[:300]}")
        yield ChaosStack(stack, client, vision2, _queries(data_root))
    finally:
        os.killpg(vision2.pid, signal.SIGCONT)
        os.killpg(vision2.pid, signal.SIGKILL)
        vision2.wait()
        stack.stop()


def submit(cs: ChaosStack, n: int) -> list[str]:
    ids = []
    for i in range(n):
        body = {"scene_id": SCENE.scene_id, "query": cs.queries[i % len(cs.queries)], "options": {"seed": i}}
        answer = cs.client.request("POST", f"{API_PREFIX}/ground", json=body)
        if answer is None or answer.status_code != 202:
            raise RuntimeError(f"submit failed: {answer and answer.status_code} {answer and answer.text[:200]}")
        ids.append(answer.json()["job_id"])
    return ids


def _status(cs: ChaosStack, job_id: str) -> dict[str, Any] | None:
    """The job's JSON; {} while the agent answers 503 or cannot be reached; None when it answers 404 (lost)."""
    answer = cs.client.request("GET", f"{API_PREFIX}/jobs/{job_id}")
    if answer is None or answer.status_code >= 500:
        return {}
    return None if answer.status_code == 404 else dict(answer.json())


def wait_running(cs: ChaosStack, ids: list[str], timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any((_status(cs, j) or {}).get("status") == "running" for j in ids):
            return
        time.sleep(0.2)


def settle(cs: ChaosStack, ids: list[str], deadline_s: float) -> Tally:
    """Poll every job until it ends or the deadline passes; count how each ended."""
    tally = Tally(submitted=len(ids))
    pending, lost = set(ids), set()
    deadline = time.monotonic() + deadline_s
    while pending and time.monotonic() < deadline:
        for job_id in sorted(pending):
            job = _status(cs, job_id)
            if job is None:
                lost.add(job_id)
                pending.discard(job_id)
            elif job.get("status") in TERMINAL:
                pending.discard(job_id)
                if job["status"] == "succeeded":
                    tally.completed += 1
                else:
                    code = (job.get("error") or {}).get("code", "no_code")
                    tally.errors[code] = tally.errors.get(code, 0) + 1
                    tally.failed_cleanly += code != "no_code"
        time.sleep(0.5)
    for job_id in pending:  # unfinished at the deadline: say where they hang
        state = f"unfinished_{(_status(cs, job_id) or {}).get('status', 'unknown')}"
        tally.errors[state] = tally.errors.get(state, 0) + 1
    tally.lost = len(lost) + len(pending)
    return tally


def _restart_after(cs: ChaosStack, name: str, sig: signal.Signals, pause_s: float = 1.0) -> None:
    """Signal the service, keep using the API while it is down (what clients see then counts), restart it."""
    cs.stack.signal(name, sig)
    end = time.monotonic() + pause_s
    while time.monotonic() < end:
        cs.client.request("GET", f"{API_PREFIX}/jobs")
        time.sleep(0.2)
    cs.stack.restart(name)


def _stall_replica(cs: ChaosStack) -> Callable[[], None]:
    os.killpg(cs.vision2.pid, signal.SIGSTOP)
    return lambda: os.killpg(cs.vision2.pid, signal.SIGCONT)


def _swap(cs: ChaosStack, changes: dict[str, dict[str, str]]) -> Callable[[], None]:
    """Restart services with changed settings; the returned undo restarts them with their own again."""
    for name, env in changes.items():
        cs.stack.restart(name, env)

    def undo() -> None:
        for name in changes:
            cs.stack.restart(name)

    return undo


#: name -> (inject before submitting?, fault). A fault returns an undo to run once the jobs have settled.
Fault = Callable[[ChaosStack], Callable[[], None] | None]
SCENARIOS: dict[str, tuple[bool, Fault]] = {
    "worker_sigkill": (False, lambda cs: _restart_after(cs, "worker", signal.SIGKILL)),
    "vision_killed": (False, lambda cs: _restart_after(cs, "vision", signal.SIGKILL)),
    "geometry_killed": (False, lambda cs: _restart_after(cs, "geometry", signal.SIGKILL)),
    "vlm_proxy_killed": (False, lambda cs: _restart_after(cs, "vlm", signal.SIGKILL)),
    "redis_restarted": (False, lambda cs: _restart_after(cs, "redis", signal.SIGTERM, pause_s=2.0)),
    "vlm_garbage": (True, lambda cs: _swap(cs, {"simvlm": {"TAB_SIMVLM_UNPARSEABLE_RATE": "1.0"}})),
    "vlm_timeout": (True, lambda cs: _swap(cs, {"simvlm": {"TAB_SIMVLM_EXTRA_LATENCY_MS": "3000"},
                                                "vlm": {"TAB_VLM_TIMEOUT_S": "1"}})),
    "replica_stalled": (False, _stall_replica),
}


def run_scenario(cs: ChaosStack, name: str, jobs: int, deadline_s: float) -> Tally:
    before, fault = SCENARIOS[name]
    seen_5xx, seen_503 = cs.client.five_xx, cs.client.unavailable
    started = time.monotonic()
    undo = fault(cs) if before else None
    ids = submit(cs, jobs)
    if not before:
        wait_running(cs, ids)
        undo = fault(cs)
    tally = settle(cs, ids, deadline_s)
    if undo is not None:
        undo()
    tally.seconds = round(time.monotonic() - started, 1)
    tally.five_xx = cs.client.five_xx - seen_5xx
    tally.unavailable_503 = cs.client.unavailable - seen_503
    log.warning("chaos %-16s %s", name, json.dumps(asdict(tally)))
    return tally


def run_fuzz(examples: int) -> dict[str, Any]:
    """schemathesis on all four services with `examples` per operation (the `make test` runs use a few)."""
    tests = ["tests/security/test_fuzz_services.py", "tests/agent/api/test_schemathesis.py"]
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests], cwd=REPO,
                          env={**os.environ, "TAB_FUZZ_EXAMPLES": str(examples)}, capture_output=True, text=True)
    if proc.returncode != 0:
        log.warning("fuzzing found failures:\n%s", proc.stdout[-4000:])
    return {"examples_per_operation": examples, "services": 4, "server_errors_found": proc.returncode != 0,
            "seconds": round(time.monotonic() - started, 1)}


def run_chaos(root: Path, scenarios: list[str], jobs: int, deadline_s: float, fuzz_examples: int) -> dict[str, Any]:
    started = time.monotonic()
    results: dict[str, Tally] = {}
    with chaos_stack(root) as cs:
        for name in scenarios:
            results[name] = run_scenario(cs, name, jobs, deadline_s)
    summary: dict[str, Any] = {
        "bench": "chaos",
        "secure_mode": True,
        "scenarios": {name: asdict(t) for name, t in results.items()},
        "submitted": sum(t.submitted for t in results.values()),
        "completed": sum(t.completed for t in results.values()),
        "failed_cleanly": sum(t.failed_cleanly for t in results.values()),
        "lost": sum(t.lost for t in results.values()),
        "five_xx": sum(t.five_xx for t in results.values()),
    }
    if fuzz_examples:
        summary["fuzz"] = run_fuzz(fuzz_examples)
    summary["wall_s"] = round(time.monotonic() - started, 1)
    return summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default=",".join(SCENARIOS),
                        help="comma-separated, from: " + ", ".join(SCENARIOS))
    parser.add_argument("--jobs", type=int, default=4, help="jobs per scenario")
    parser.add_argument("--deadline-s", type=float, default=240.0, help="longest wait for a scenario's jobs")
    parser.add_argument("--fuzz-examples", type=int, default=100, help="schemathesis examples per operation (0: skip)")
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT, help="state, logs and data of the chaos stack")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    names = [s for s in args.scenarios.split(",") if s]
    unknown = sorted(set(names) - set(SCENARIOS))
    if unknown:
        parser.error(f"unknown scenarios: {unknown}")
    summary = run_chaos(args.root, names, args.jobs, args.deadline_s, args.fuzz_examples)
    sys.stdout.write(json.dumps(summary) + "\n")
    return 0 if summary["lost"] == 0 and summary["five_xx"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
