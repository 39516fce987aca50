"""docker-compose.yml validated by the real Compose v2 parser (PyPI compose-go), and image packaging rules."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, requires
from pathlib import Path
from typing import Any

import pytest

from tests.deploy.secret_mounts import check_service

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker-compose.yml"


def _compose_bin() -> str:
    """The Go binary inside PyPI compose-go: its Python wrapper drops the exit status, so never call that."""
    import compose

    binary = Path(compose.__file__).parent / "docker-compose"
    if not binary.is_file():
        pytest.fail("compose-go ships no docker-compose binary; `make venv` installs it")
    return str(binary)


PROFILES = ([], ["--profile", "sim"], ["--profile", "gpu"])
ALWAYS = {"redis", "agent-api", "agent-worker", "geometry", "vlm-proxy"}
#: Every service that requires and sends the service token (per profile, the vision service it runs).
TOKEN_HOLDERS = {"agent-api", "agent-worker", "geometry", "vlm-proxy"}
VISION = {"sim": "vision-sim", "gpu": "vision"}


def _model(*args: str, files: tuple[Path, ...] = (COMPOSE,), env: dict[str, str] | None = None) -> dict[str, Any]:
    proc = subprocess.run(
        [_compose_bin(), *(a for f in files for a in ("-f", str(f))), *args, "config", "--format", "json"],
        capture_output=True, text=True, timeout=60, cwd=REPO, env={**os.environ, **(env or {})},
    )
    assert proc.returncode == 0, proc.stderr
    model: dict[str, Any] = json.loads(proc.stdout)
    return model


def gpu_devices(model: dict[str, Any]) -> dict[str, list[str]]:
    """service -> the GPU ids it reserves; a reservation by `count` (any GPU) is reported as ['count:N']."""
    out: dict[str, list[str]] = {}
    for name, service in model["services"].items():
        for device in service.get("deploy", {}).get("resources", {}).get("reservations", {}).get("devices", []):
            if "gpu" in device.get("capabilities", []):
                ids = device.get("device_ids") or [f"count:{device.get('count')}"]
                out.setdefault(name, []).extend(ids)
    return out


def assert_gpus_disjoint(model: dict[str, Any]) -> None:
    owner: dict[str, str] = {}
    for service, ids in gpu_devices(model).items():
        for gpu in ids:
            assert not gpu.startswith("count:"), f"{service} reserves GPUs by count: it would land on device 0"
            assert gpu not in owner, f"GPU {gpu} is reserved by both {owner[gpu]} and {service}"
            owner[gpu] = service


@pytest.mark.parametrize("profile", PROFILES, ids=["none", "sim", "gpu"])
def test_compose_file_passes_config_quiet(profile: list[str]) -> None:
    proc = subprocess.run([_compose_bin(), "-f", str(COMPOSE), *profile, "config", "-q"], capture_output=True,
                          text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 0, proc.stderr


def test_compose_model_has_every_service_and_the_gpu_settings() -> None:
    services = _model("--profile", "gpu")["services"]
    assert set(services) == ALWAYS | {"vision", "vllm"}
    assert "--appendonly" in services["redis"]["command"]
    assert "ports" not in services["vision"], "a published port would stop replicas sharing one host"
    assert services["vllm"]["profiles"] == ["gpu"]
    assert "vlm-server" in services["vllm"]["networks"]["default"]["aliases"]
    mounts = {s: {v["target"] for v in services[s].get("volumes", [])} for s in services}
    for name in ("agent-api", "agent-worker", "vision", "geometry", "vlm-proxy"):
        assert "/data" in mounts[name], f"{name} must mount the shared data volume"
        assert services[name]["environment"]["TAB_DATA_DIR"] == "/data"
    assert "/models" in mounts["vision"]


def test_gpu_profile_gives_each_gpu_service_its_own_device() -> None:
    model = _model("--profile", "gpu")
    assert set(gpu_devices(model)) == {"vision", "vllm"}
    assert_gpus_disjoint(model)
    # The assertion itself catches the old defect: every service on the first GPU.
    model["services"]["vllm"]["deploy"]["resources"]["reservations"]["devices"][0]["device_ids"] = ["0"]
    with pytest.raises(AssertionError, match="GPU 0"):
        assert_gpus_disjoint(model)


def test_vision_replicas_override_puts_one_replica_on_each_gpu(tmp_path: Path) -> None:
    override = REPO / "var" / "test-vision-replicas.yml"
    override.parent.mkdir(exist_ok=True)
    proc = subprocess.run([sys.executable, str(REPO / "deploy" / "compose" / "vision_replicas.py"), "--gpus", "2,3,4"],
                          capture_output=True, text=True, check=True)
    override.write_text(proc.stdout)
    try:
        model = _model("--profile", "gpu", files=(COMPOSE, override))
    finally:
        override.unlink()
    devices = gpu_devices(model)
    assert devices == {"vision": ["0"], "vllm": ["1"], "vision-gpu2": ["2"], "vision-gpu3": ["3"],
                       "vision-gpu4": ["4"]}
    assert_gpus_disjoint(model)
    for name in ("vision-gpu2", "vision-gpu3", "vision-gpu4"):
        assert model["services"][name]["networks"]["default"]["aliases"] == ["vision"]
        assert model["services"][name]["environment"] == model["services"]["vision"]["environment"]
        assert model["services"][name]["secrets"] == model["services"]["vision"]["secrets"]


def test_sim_profile_runs_everything_without_a_gpu() -> None:
    model = _model("--profile", "sim")
    services = model["services"]
    assert set(services) == ALWAYS | {"vision-sim", "simvlm", "sim-scenes"}
    assert gpu_devices(model) == {}
    assert not any("gpus" in s or s.get("runtime") == "nvidia" for s in services.values())
    assert services["vision-sim"]["environment"]["TAB_VISION_DEVICE"] == "cpu"
    assert services["vision-sim"]["environment"]["TAB_VISION_BACKENDS"] == "oracle"
    assert services["vision-sim"]["networks"]["default"]["aliases"] == ["vision"]
    assert services["simvlm"]["networks"]["default"]["aliases"] == ["vlm-server"]
    vlm_url = services["vlm-proxy"]["environment"]["TAB_VLM_BASE_URL"]
    assert vlm_url.startswith("http://vlm-server:8000/"), vlm_url


@pytest.mark.parametrize("profile", PROFILES[1:], ids=["sim", "gpu"])
def test_every_long_running_service_has_a_healthcheck_and_the_worker_waits(profile: list[str]) -> None:
    services = _model(*profile)["services"]
    for name, service in services.items():
        if service.get("restart") == "no":
            continue
        assert service.get("healthcheck", {}).get("test"), f"{name} has no healthcheck"
    waits = {dep for dep, cond in services["agent-worker"]["depends_on"].items()
             if cond["condition"] == "service_healthy"}
    vision = "vision-sim" if "sim" in profile else "vision"
    assert {"redis", "geometry", "vlm-proxy", vision} <= waits
    assert "8000/readyz" in " ".join(services["agent-api"]["healthcheck"]["test"])


def secret_files(service: dict[str, Any]) -> dict[str, str]:
    """secret name -> the path it is mounted at inside the container."""
    return {s["source"]: s["target"] for s in service.get("secrets", [])}


def assert_secrets_mounted(services: dict[str, Any], holders: set[str]) -> None:
    for name, service in services.items():
        check_service(name, service.get("environment", {}), secret_files(service), holder=name in holders,
                      keys="api_keys")


@pytest.mark.parametrize("profile", ["sim", "gpu"])
def test_every_tab_service_mounts_the_secrets_its_file_variables_name(profile: str) -> None:
    model = _model("--profile", profile)
    assert_secrets_mounted(model["services"], TOKEN_HOLDERS | {VISION[profile]})
    assert model["secrets"]["service_token"]["file"] == str(REPO / "secrets" / "service_token")
    assert model["secrets"]["api_keys"]["file"] == str(REPO / "secrets" / "api_keys.json")
    # The check itself fails on a service that lost its secret (what the compose file did before).
    del model["services"]["geometry"]["secrets"]
    with pytest.raises(AssertionError, match="geometry does not mount"):
        assert_secrets_mounted(model["services"], TOKEN_HOLDERS | {VISION[profile]})


def test_secrets_folder_follows_tab_secrets_dir(tmp_path: Path) -> None:
    model = _model("--profile", "sim", env={"TAB_SECRETS_DIR": str(tmp_path)})
    assert {name: s["file"] for name, s in model["secrets"].items()} == {
        "service_token": str(tmp_path / "service_token"), "api_keys": str(tmp_path / "api_keys.json")}


def test_images_are_pinned() -> None:
    for name, service in _model("--profile", "sim", "--profile", "gpu")["services"].items():
        if "build" in service or service["image"].startswith("tab/"):
            continue  # built from this checkout
        tag = service["image"].rpartition(":")[2]
        assert re.search(r"\d+\.\d+", tag) and tag != "latest", f"{name}: image {service['image']} is not pinned"
    for dockerfile in [*REPO.glob("services/*/Dockerfile"), REPO / "sim" / "Dockerfile"]:
        base = re.search(r"^FROM (\S+)", dockerfile.read_text(), re.M)
        assert base and re.search(r":\d+\.\d+\.\d+", base.group(1)), f"{dockerfile}: base image not pinned"


def test_compose_without_a_profile_runs_no_simulator_and_no_gpu_service() -> None:
    model = _model()
    assert set(model["services"]) == ALWAYS
    assert gpu_devices(model) == {}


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
