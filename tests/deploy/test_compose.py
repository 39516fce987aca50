"""docker-compose.yml validated by the real Compose v2 parser (PyPI compose-go), and image packaging rules."""

from __future__ import annotations

import json
import re
import subprocess
from importlib.metadata import PackageNotFoundError, requires
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker-compose.yml"


def _compose_bin() -> str:
    """The Go binary inside PyPI compose-go: its Python wrapper drops the exit status, so never call that."""
    import compose

    binary = Path(compose.__file__).parent / "docker-compose"
    if not binary.is_file():
        pytest.fail("compose-go ships no docker-compose binary; `make venv` installs it")
    return str(binary)


def _config(path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [_compose_bin(), "-f", str(path), *args, "config", "--format", "json"],
        capture_output=True, text=True, timeout=60, cwd=path.parent,
    )


def test_compose_file_passes_config_quiet() -> None:
    proc = subprocess.run([_compose_bin(), "-f", str(COMPOSE), "config", "-q"], capture_output=True, text=True,
                          timeout=60, cwd=REPO)
    assert proc.returncode == 0, proc.stderr


def test_compose_model_has_every_service_and_the_gpu_settings() -> None:
    proc = _config(COMPOSE, "--profile", "gpu")
    assert proc.returncode == 0, proc.stderr
    model = json.loads(proc.stdout)
    services = model["services"]
    assert set(services) == {"redis", "agent-api", "agent-worker", "vision", "geometry", "vlm-proxy", "vllm"}
    assert "--appendonly" in services["redis"]["command"]
    gpu = services["vision"]["deploy"]["resources"]["reservations"]["devices"][0]
    assert gpu["capabilities"] == ["gpu"]
    assert "ports" not in services["vision"], "a published port would stop `--scale vision=N`"
    assert services["vllm"]["profiles"] == ["gpu"]
    mounts = {s: {v["target"] for v in services[s].get("volumes", [])} for s in services}
    for name in ("agent-api", "agent-worker", "vision", "geometry", "vlm-proxy"):
        assert "/data" in mounts[name], f"{name} must mount the shared data volume"
        assert services[name]["environment"]["TAB_DATA_DIR"] == "/data"


def test_compose_without_gpu_profile_leaves_vllm_out() -> None:
    proc = _config(COMPOSE)
    assert proc.returncode == 0, proc.stderr
    assert "vllm" not in json.loads(proc.stdout)["services"]


def test_validator_rejects_a_broken_file(tmp_path: Path) -> None:
    broken = tmp_path / "docker-compose.yml"
    broken.write_text(COMPOSE.read_text().replace("    condition: service_healthy", "    condition: service_healthy\n"
                                                  "    nosuchservice:\n      condition: service_started", 1))
    proc = subprocess.run([_compose_bin(), "-f", str(broken), "config", "-q"], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert proc.returncode != 0
    assert "nosuchservice" in proc.stderr


def _closure(dist: str, seen: set[str] | None = None) -> set[str]:
    """Names of every installed distribution `dist` pulls in (extras excluded)."""
    seen = set() if seen is None else seen
    key = dist.lower().replace("_", "-")
    if key in seen:
        return seen
    seen.add(key)
    try:
        reqs = requires(dist) or []
    except PackageNotFoundError:
        return seen
    for req in reqs:
        if "extra ==" in req:
            continue
        name = re.split(r"[ <>=!~;\[(]", req, maxsplit=1)[0]
        _closure(name, seen)
    return seen


@pytest.mark.parametrize("dist", ["tab-agent", "tab-geometry", "tab-vlm-proxy"])
def test_cpu_service_images_do_not_pull_torch(dist: str) -> None:
    closure = _closure(dist)
    assert "tab-schemas" in closure
    assert not closure & {"torch", "torchvision", "transformers"}, sorted(closure)


def test_vision_image_declares_the_model_stack() -> None:
    assert {"torch", "transformers"} <= _closure("tab-vision")
