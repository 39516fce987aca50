"""Each service image starts: its Dockerfile's own pip installs, replayed into a fresh virtualenv, then served.

There is no Docker engine here, so the test does what `docker build` would do as far as Python goes: it copies
exactly the paths the Dockerfile COPYs into an empty "/app", runs exactly its `RUN pip install` lines (ARG
defaults expanded by bash, as the shell in the image would) inside a new virtualenv that sees no other
site-packages, then starts the image's command on a free port until `/readyz` answers 200 (simulator
backends). An undeclared dependency (jinja2, python-multipart), a too-old pin (fastapi.sse) or a missing file
fails here exactly as the container would crash. Only the package indexes differ: `--index-url` (the CPU torch
index) is dropped in favour of this machine's pip configuration, which serves the same locked versions.

Virtualenvs live under `var/cache/images/<service>-<key>`, keyed on the Dockerfile, the lock and every file
copied in: a rerun with the same inputs starts the already-built environment; any change rebuilds it.
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from tab_eval.stack import devstack_module
from tests.utils.redis_server import RedisProcess

REPO = Path(__file__).resolve().parents[2]
CACHE = REPO / "var" / "cache" / "images"
SKIPPED = ("__pycache__", "*.pyc", "*.egg-info", "build", ".pytest_cache")
IGNORED = shutil.ignore_patterns(*SKIPPED)
INDEX_OPTIONS = ("--index-url", "-i", "--extra-index-url")


@dataclass
class Dockerfile:
    """What the test needs of a Dockerfile: ARG defaults, COPY pairs, pip install argument lists, CMD."""

    path: Path
    args: dict[str, str] = field(default_factory=dict)
    copies: list[tuple[str, str]] = field(default_factory=list)
    pip_installs: list[list[str]] = field(default_factory=list)
    workdir: str = "/"

    @classmethod
    def parse(cls, path: Path) -> Dockerfile:
        spec = cls(path)
        text = re.sub(r"\\\n", " ", path.read_text())
        for line in text.splitlines():
            word, _, rest = line.strip().partition(" ")
            rest = rest.strip()
            if word == "ARG":
                name, _, default = rest.partition("=")
                spec.args[name] = default.strip('"')
            elif word == "WORKDIR":
                spec.workdir = rest
            elif word == "COPY":
                src, dst = shlex.split(rest)
                spec.copies.append((src, dst))
            elif word == "RUN" and rest.startswith("pip install"):
                spec.pip_installs.append(spec._expand(rest.removeprefix("pip install")))
        return spec

    def _expand(self, words: str) -> list[str]:
        """The argument list the image's /bin/sh would pass pip (ARG defaults in the environment)."""
        out = subprocess.run(["bash", "-c", f"printf '%s\\0' {words}"], env={**self.args, "PATH": os.environ["PATH"]},
                             capture_output=True, check=True)
        return [a for a in out.stdout.decode().split("\0") if a]

    def key(self) -> str:
        """Digest of the Dockerfile and of every file it copies in (the image's inputs)."""
        digest = hashlib.sha256(self.path.read_bytes())
        for src, _ in self.copies:
            root = REPO / src
            files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
            for file in files:
                if any(IGNORED("", [part]) for part in file.relative_to(REPO).parts):
                    continue
                digest.update(file.relative_to(REPO).as_posix().encode())
                digest.update(file.read_bytes())
        return digest.hexdigest()[:16]


def _without_index_options(args: list[str]) -> list[str]:
    kept: list[str] = []
    skip = False
    for arg in args:
        if skip:
            skip = False
        elif arg in INDEX_OPTIONS:
            skip = True
        elif not arg.startswith(tuple(f"{o}=" for o in INDEX_OPTIONS)):
            kept.append(arg)
    return kept


def _clean_env(**extra: str) -> dict[str, str]:
    """The process environment minus anything that would let the new venv see our packages."""
    env = {k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME"}}
    return {**env, **extra}


def build_image_venv(name: str, dockerfile: Path) -> Path:
    """A virtualenv holding exactly what `dockerfile` installs; reused while its inputs are unchanged."""
    spec = Dockerfile.parse(dockerfile)
    assert spec.pip_installs, f"{dockerfile} installs nothing with pip"
    assert spec.workdir == "/app", "the Dockerfile must build in /app (paths below are relative to it)"
    target = CACHE / f"{name}-{spec.key()}"
    if (target / ".complete").exists():
        return target / "venv"
    for stale in CACHE.glob(f"{name}-*"):
        shutil.rmtree(stale, ignore_errors=True)
    app = target / "app"
    for src, dst in spec.copies:
        dest = app / dst
        if (REPO / src).is_dir():
            shutil.copytree(REPO / src, dest, ignore=IGNORED)
        else:
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / src, dest)
    venv = target / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, env=_clean_env())
    for args in spec.pip_installs:
        proc = subprocess.run(
            [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--prefer-binary", "--no-compile",
             *_without_index_options(args)],
            cwd=app, capture_output=True, text=True, env=_clean_env(), timeout=1200,
        )
        assert proc.returncode == 0, f"pip install {args} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    (target / ".complete").touch()
    return venv


@dataclass
class Case:
    """One service: the Dockerfile it is built from, the image command, and its environment in compose."""

    dockerfile: str
    command: list[str]
    env: dict[str, str]
    ready_path: str = "/readyz"
    #: Modules the simulator backends never load but the real ones do (the model stack must import too).
    imports: tuple[str, ...] = ()


def _cases(port: int) -> dict[str, Case]:
    p = str(port)
    return {
        "agent-api": Case("services/agent/Dockerfile", ["agent-api"], {"TAB_AGENT_PORT": p}),
        "agent-worker": Case("services/agent/Dockerfile", ["agent-worker"], {"TAB_AGENT_WORKER_PORT": p}),
        "vision": Case("services/vision/Dockerfile", ["tab-vision"],
                       {"TAB_VISION_PORT": p, "TAB_VISION_BACKENDS": "oracle", "TAB_VISION_DEVICE": "cpu"},
                       imports=("tab_vision.backends.hf", "tab_vision.backends.loader")),
        "geometry": Case("services/geometry/Dockerfile", ["tab-geometry"], {"TAB_GEOMETRY_PORT": p}),
        "vlm-proxy": Case("services/vlm-proxy/Dockerfile", ["tab-vlm-proxy"],
                          {"TAB_VLM_PORT": p, "TAB_VLM_BACKEND": "openai"}),
        "simvlm": Case("sim/Dockerfile", ["python", "-m", "tab_sim.vlm", "--host", "127.0.0.1", "--port", p], {},
                       ready_path="/v1/models"),
    }


@pytest.fixture
def sim_vlm(tmp_path: Path) -> Iterator[str]:
    """The simulated VLM from the dev environment, as the upstream of the vlm-proxy case."""
    port = devstack_module().free_port()
    proc = subprocess.Popen([sys.executable, "-m", "tab_sim.vlm", "--port", str(port), "--data-dir", str(tmp_path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        _wait_ok(url + "/v1/models", proc, 60)
        yield url + "/v1"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _wait_ok(url: str, proc: subprocess.Popen[bytes], timeout_s: float) -> httpx.Response:
    deadline = time.monotonic() + timeout_s
    last = "no answer"
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"process exited with {proc.returncode} before {url} answered")
        try:
            response = httpx.get(url, timeout=2)
            if response.status_code == 200:
                return response
            last = f"{response.status_code} {response.text[:300]}"
        except httpx.HTTPError as exc:
            last = type(exc).__name__
        time.sleep(0.3)
    raise AssertionError(f"{url} not ready after {timeout_s} s: {last}")


@pytest.fixture(scope="session")
def image_venvs(request: pytest.FixtureRequest) -> dict[str, Path]:
    """Build the environments of every image the selected tests need, in parallel (pip mostly waits on I/O)."""
    wanted = {item.callspec.params["service"] for item in request.session.items
              if item.originalname == "test_image_installs_and_serves" and hasattr(item, "callspec")}
    dockerfiles = {_cases(0)[service].dockerfile for service in wanted}
    with ThreadPoolExecutor(max_workers=3) as pool:
        built = pool.map(lambda d: (d, build_image_venv(Path(d).parent.name, REPO / d)), sorted(dockerfiles))
        return dict(built)


#: The vision image's case installs torch and transformers (gigabytes, several minutes on a fresh clone): `make test`
#: skips it unless TAB_TEST_VISION_IMAGE=1, which `make image-check` sets (every case, vision included).
VISION_IMAGE = os.environ.get("TAB_TEST_VISION_IMAGE") == "1"
SERVICES = [
    "agent-api", "agent-worker", "geometry", "vlm-proxy", "simvlm",
    pytest.param("vision", marks=[pytest.mark.slow, pytest.mark.skipif(
        not VISION_IMAGE, reason="installs torch: run `make image-check` (TAB_TEST_VISION_IMAGE=1)")]),
]


@pytest.mark.e2e
@pytest.mark.timeout(1500)
@pytest.mark.parametrize("service", SERVICES)
def test_image_installs_and_serves(service: str, tmp_path: Path, redis_server: RedisProcess,
                                   image_venvs: dict[str, Path], request: pytest.FixtureRequest) -> None:
    port = devstack_module().free_port()
    case = _cases(port)[service]
    venv = image_venvs[case.dockerfile]
    data = tmp_path / "data"
    data.mkdir()
    env = _clean_env(
        TAB_DATA_DIR=str(data), TAB_LOG_JSON="true", PATH=f"{venv / 'bin'}:{os.environ['PATH']}",
        TAB_AGENT_REDIS_URL=redis_server.url, TAB_AGENT_KEY_PREFIX=f"img{port}",
        **({"TAB_VLM_BASE_URL": request.getfixturevalue("sim_vlm")} if service == "vlm-proxy" else {}),
        **case.env,
    )
    log = tmp_path / "service.log"
    with log.open("wb") as out:
        proc = subprocess.Popen(case.command, env=env, stdout=out, stderr=subprocess.STDOUT, cwd=tmp_path,
                                start_new_session=True)
    try:
        try:
            _wait_ok(f"http://127.0.0.1:{port}{case.ready_path}", proc, 240)
        except AssertionError as exc:
            raise AssertionError(f"{exc}\n--- {service} log ---\n{log.read_text()[-4000:]}") from None
        if case.ready_path == "/readyz":
            metrics = httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=5)
            assert metrics.status_code == 200 and "tab_" in metrics.text
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    # Imports must come from the image's own site-packages, never from the checkout.
    code = "".join(f"import {m}; " for m in case.imports) + "import tab_schemas; print(tab_schemas.__file__)"
    where = subprocess.run([str(venv / "bin" / "python"), "-c", code], capture_output=True, text=True,
                           env=_clean_env(), cwd=tmp_path, timeout=300)
    assert where.returncode == 0, where.stderr[-3000:]
    assert str(venv) in where.stdout, where.stdout


def test_dockerfile_parser_sees_every_install() -> None:
    """The replay above is only as good as the parse: every RUN that calls pip must be seen, ARGs expanded."""
    for dockerfile in [*REPO.glob("services/*/Dockerfile"), REPO / "sim" / "Dockerfile"]:
        spec = Dockerfile.parse(dockerfile)
        runs = re.sub(r"\\\n", " ", dockerfile.read_text()).count("pip install")
        assert len(spec.pip_installs) == runs, dockerfile
        for args in spec.pip_installs:
            assert args[args.index("-c") + 1] == "requirements/lock.txt", f"{dockerfile} installs without the lock"
        assert all(src == dst for src, dst in spec.copies), f"{dockerfile}: COPY must mirror the repository layout"
    vlm = Dockerfile.parse(REPO / "services" / "vlm-proxy" / "Dockerfile")
    assert "./services/vlm-proxy" in vlm.pip_installs[0], vlm.pip_installs
