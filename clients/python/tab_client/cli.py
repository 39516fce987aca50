"""`tab`: scenes, grounding and jobs from a terminal (rich tables and a live progress bar), or for scripts with
`--json` on every command (one JSON document on stdout; errors as the API's envelope, exit status 1)."""

from __future__ import annotations

import json
import sys
import webbrowser
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import BaseModel, ValidationError
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from tab_client.core import DEFAULT_URL, ApiError
from tab_client.sync import Client
from tab_schemas.agent import JobEvent, JobPublic, JobStatus

app = typer.Typer(help="Ground sentences in 3D scans through the TAB agent API.", no_args_is_help=True)
scenes_app = typer.Typer(help="Register and list scenes.", no_args_is_help=True)
jobs_app = typer.Typer(help="List, inspect, cancel and download jobs.", no_args_is_help=True)
app.add_typer(scenes_app, name="scenes")
app.add_typer(jobs_app, name="jobs")

out = Console()
err = Console(stderr=True)

Json = Annotated[bool, typer.Option("--json", help="Print one JSON document instead of tables.")]
Url = Annotated[str, typer.Option("--url", envvar="TAB_URL", help="Base URL of the agent API.")]
ApiKey = Annotated[str | None, typer.Option(
    "--api-key", envvar="TAB_API_KEY", show_default=False,
    help="API key of a secure-mode API, sent as `Authorization: Bearer` (prefer the environment variable: a flag "
    "shows in the process list and the shell history).")]


def _dump(value: Any) -> Any:
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    if isinstance(value, list):
        return [_dump(v) for v in value]
    if isinstance(value, dict):
        return {k: _dump(v) for k, v in value.items()}
    return value


@contextmanager
def _session(url: str, api_key: str | None, as_json: bool) -> Iterator[Client]:
    """A client; API and input errors end the command with status 1, as an envelope under --json."""
    try:
        with Client(url, api_key=api_key) as client:
            yield client
    except ApiError as exc:
        _fail(exc.as_dict(), f"{exc.code}: {exc.message}", as_json)
    except (ValidationError, ValueError, OSError) as exc:
        body = {"error": {"code": "invalid_input", "message": str(exc), "details": {}}}
        _fail(body, str(exc), as_json)


def _fail(body: dict[str, Any], text: str, as_json: bool) -> None:
    if as_json:
        sys.stdout.write(json.dumps(body) + "\n")
    else:
        err.print(f"[red]error[/]: {text}")
    raise typer.Exit(1)


def _emit(value: Any, as_json: bool, render: Callable[[], None]) -> None:
    if as_json:
        sys.stdout.write(json.dumps(_dump(value)) + "\n")
    else:
        render()


def _box_text(job: JobPublic) -> str:
    res = job.result
    if res is None:
        reason = f": {job.error.code}: {job.error.message}" if job.error else ""
        return f"job {job.job_id} {job.status.value}{reason}"
    center = ", ".join(f"{v:.3f}" for v in res.aabb.center)
    size = ", ".join(f"{v:.3f}" for v in res.aabb.size)
    return f"box center [{center}] size [{size}]  confidence {res.confidence:.3f}  points {res.num_points}"


def _accounting_table(job: JobPublic) -> Table:
    acc = job.accounting
    table = Table("accounting", "value", show_header=False)
    for key, value in (("VLM calls", acc.vlm.model_calls), ("VLM images", acc.vlm.images),
                       ("VLM tokens", acc.vlm.prompt_tokens + acc.vlm.completion_tokens),
                       ("vision frames (not cached)", acc.vision.frames - acc.vision.cache_hits),
                       ("geometry calls", acc.geometry_calls), ("sequential model rounds", acc.critical_path_rounds),
                       ("wall s", job.timings.get("total", "–"))):
        table.add_row(key, str(value))
    return table


def _show_job(job: JobPublic) -> None:
    out.print(f"[bold]{job.job_id}[/]  {job.status.value}  scene {job.scene_id}  “{job.query}”")
    out.print(f"stage {job.stage or '–'}  progress {job.progress:.0%}  attempts {job.attempts}")
    out.print(_box_text(job))
    if job.status in (JobStatus.succeeded, JobStatus.failed, JobStatus.cancelled):
        out.print(_accounting_table(job))


def _jobs_table(jobs: list[JobPublic]) -> Table:
    table = Table("job", "scene", "query", "status", "stage", "progress", "created")
    for j in jobs:
        table.add_row(j.job_id, j.scene_id, j.query[:50], j.status.value, j.stage or "", f"{j.progress:.0%}",
                      j.created_at.strftime("%Y-%m-%d %H:%M:%S"))
    return table


@scenes_app.command("add")
def scenes_add(
    paths: Annotated[list[str], typer.Argument(help="Local scan folders or archives (.zip, .tar, .tar.gz).")],
    scene_id: Annotated[str | None, typer.Option(help="Scene id (one path only); default: the name.")] = None,
    max_frames: Annotated[int | None, typer.Option(help="Subsample evenly to at most this many frames.")] = None,
    server_path: Annotated[bool, typer.Option(help="PATHS are folders under the server's data root.")] = False,
    url: Url = DEFAULT_URL, api_key: ApiKey = None, as_json: Json = False,
) -> None:
    """Register one or more scans (uploaded, or already on the server with --server-path)."""
    if scene_id and len(paths) > 1:
        _fail({"error": {"code": "invalid_input", "message": "--scene-id needs exactly one path"}},
              "--scene-id needs exactly one path", as_json)
    with _session(url, api_key, as_json) as client:
        added = []
        for path in paths:
            if not server_path and not Path(path).exists():
                raise ValueError(f"no such file or folder: {path}")
            added.append(client.register_scene(None if server_path else path, scene_id=scene_id,
                                               server_path=path if server_path else None, max_frames=max_frames))
            if not as_json:
                out.print(f"registered [bold]{added[-1].scene_id}[/] ({added[-1].num_valid_frames} valid frames)")
        _emit(added, as_json, lambda: None)


@scenes_app.command("list")
def scenes_list(url: Url = DEFAULT_URL, api_key: ApiKey = None, as_json: Json = False) -> None:
    """Every registered scene."""
    with _session(url, api_key, as_json) as client:
        scenes = client.scenes()
        table = Table("scene", "layout", "frames", "valid", "ground truth")
        for s in scenes:
            table.add_row(s.scene_id, s.layout, str(s.num_frames), str(s.num_valid_frames),
                          "yes" if s.has_ground_truth else "no")
        _emit(scenes, as_json, lambda: out.print(table))


@app.command("ground")
def ground(
    scene: Annotated[str, typer.Argument(help="A registered scene id.")],
    query: Annotated[str, typer.Argument(help="The sentence describing the target object.")],
    options: Annotated[str | None, typer.Option(help='GroundOptions as JSON, e.g. \'{"mge": false}\'.')] = None,
    wait: Annotated[bool, typer.Option("--wait", help="Follow the job to its end.")] = False,
    object_id: Annotated[str | None, typer.Option(help="Benchmark object id (ScanRefer export).")] = None,
    ann_id: Annotated[str | None, typer.Option(help="Benchmark annotation id (ScanRefer export).")] = None,
    url: Url = DEFAULT_URL, api_key: ApiKey = None, as_json: Json = False,
) -> None:
    """Submit a grounding job; with --wait, a live progress bar and then the box, confidence and accounting."""
    with _session(url, api_key, as_json) as client:
        parsed = json.loads(options) if options else None
        job = client.ground(scene, query, parsed, object_id=object_id, ann_id=ann_id)
        if not wait:
            _emit(job.state, as_json, lambda: out.print(f"submitted [bold]{job.job_id}[/]; viewer: "
                                                        f"{client.viewer_url(job.job_id)}"))
            return
        final = job.wait() if as_json else _follow(job)
        _emit(final, as_json, lambda: _show_job(final))
        if final.status != JobStatus.succeeded:
            raise typer.Exit(1)


def _follow(job: Any) -> JobPublic:
    """Wait with a progress bar fed by the job's `stage` and `progress` events."""
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=err, transient=True) as bar:
        task = bar.add_task("queued", total=1.0)

        def update(event: JobEvent) -> None:
            if event.type in ("stage", "progress") and "progress" in event.data:
                bar.update(task, description=event.stage or "", completed=float(event.data["progress"]))
            elif event.type == "status":
                bar.update(task, description=str(event.data.get("status")))

        return job.wait(on_event=update)  # type: ignore[no-any-return]


@jobs_app.command("list")
def jobs_list(
    status: Annotated[JobStatus | None, typer.Option(help="Only jobs in this status.")] = None,
    limit: Annotated[int, typer.Option(min=1, max=100)] = 20, url: Url = DEFAULT_URL, api_key: ApiKey = None,
    as_json: Json = False,
) -> None:
    """Jobs, newest first."""
    with _session(url, api_key, as_json) as client:
        page = client.jobs(status=status, limit=limit)
        _emit(page, as_json, lambda: out.print(_jobs_table(page.data)))


@jobs_app.command("show")
def jobs_show(job_id: str, url: Url = DEFAULT_URL, api_key: ApiKey = None, as_json: Json = False) -> None:
    """A job's state, box and accounting."""
    with _session(url, api_key, as_json) as client:
        job = client.job(job_id).state
        _emit(job, as_json, lambda: _show_job(job))


@jobs_app.command("cancel")
def jobs_cancel(job_id: str, url: Url = DEFAULT_URL, api_key: ApiKey = None, as_json: Json = False) -> None:
    """Cancel a queued or running job."""
    with _session(url, api_key, as_json) as client:
        job = client.job(job_id).cancel()
        _emit(job, as_json, lambda: out.print(f"{job_id}: {job.status.value} (cancellation requested)"))


@jobs_app.command("delete")
def jobs_delete(job_id: str, url: Url = DEFAULT_URL, api_key: ApiKey = None, as_json: Json = False) -> None:
    """Remove a finished job and its files."""
    with _session(url, api_key, as_json) as client:
        client.job(job_id).delete()
        _emit({"job_id": job_id, "deleted": True}, as_json, lambda: out.print(f"{job_id} deleted"))


@jobs_app.command("artifacts")
def jobs_artifacts(
    job_id: str,
    download: Annotated[list[str] | None, typer.Option(help="Save this file, export or result artifact.")] = None,
    dest: Annotated[Path, typer.Option(help="Folder (or file) to save downloads to.")] = Path("."),
    url: Url = DEFAULT_URL, api_key: ApiKey = None, as_json: Json = False,
) -> None:
    """List a job's files (and exports); --download NAME saves one (repeatable)."""
    with _session(url, api_key, as_json) as client:
        job = client.job(job_id)
        if download:
            if len(download) > 1:
                dest.mkdir(parents=True, exist_ok=True)
            saved = [str(job.download(name, dest)) for name in download]
            _emit({"saved": saved}, as_json, lambda: [out.print(f"saved {p}") for p in saved])
            return
        files = job.artifacts()
        exports = job.state.links.exports if job.state.links else {}
        table = Table("name", "bytes")
        for f in files:
            table.add_row(f.name, str(f.size_bytes))
        for name in exports:
            table.add_row(f"{name} (export)", "")
        _emit({"data": files, "exports": exports}, as_json, lambda: out.print(table))


@app.command("open")
def open_job(
    job_id: str,
    print_only: Annotated[bool, typer.Option("--print-only", help="Print the URL; start no browser.")] = False,
    url: Url = DEFAULT_URL, api_key: ApiKey = None, as_json: Json = False,
) -> None:
    """Open the job's viewer page in a browser."""
    with _session(url, api_key, as_json) as client:
        client.job(job_id)
        page = client.viewer_url(job_id)
        if not print_only:
            webbrowser.open(page)
        _emit({"url": page}, as_json, lambda: out.print(page))


def main() -> None:
    app(prog_name="tab")


if __name__ == "__main__":
    sys.exit(main())
