"""deploy/k8s renders with the real kustomize (kubectl) and validates against the Kubernetes schemas offline.

Beyond schema validity the manifests must agree with the code: the agent's configured vision URL names the
headless vision Service, KEDA watches the list saq really fills, every container has probes and requests,
and only the GPU services ask for GPUs.
"""

from __future__ import annotations

import copy
import shutil
import subprocess
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import kubernetes_validate
import pytest
import yaml
from redis.asyncio import Redis
from saq.queue.redis import RedisQueue

from tab_agent.config import Settings
from tests.deploy.secret_mounts import SECRET_ENV, check_service

REPO = Path(__file__).resolve().parents[2]
K8S = REPO / "deploy" / "k8s"
OVERLAYS = ("sim", "gpu")
#: Oldest Kubernetes release the manifests target (PodDisruptionBudget policy/v1, CronJob batch/v1, ...).
KUBERNETES_VERSION = "1.29.0"
#: Custom resources, whose schemas ship with their operators, not with Kubernetes: checked by hand below.
CRDS = {("keda.sh/v1alpha1", "ScaledObject")}
WORKLOADS = ("Deployment", "StatefulSet")
GPU = "nvidia.com/gpu"


def render(path: Path) -> list[dict[str, Any]]:
    kubectl = shutil.which("kubectl")
    if kubectl is None:
        pytest.skip("kubectl (with its built-in kustomize) is not installed")
    proc = subprocess.run([kubectl, "kustomize", str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return [doc for doc in yaml.safe_load_all(proc.stdout) if doc]


@pytest.fixture(scope="module", params=OVERLAYS)
def overlay(request: pytest.FixtureRequest) -> tuple[str, list[dict[str, Any]]]:
    return request.param, render(K8S / "overlays" / request.param)


def by_kind(docs: list[dict[str, Any]], kind: str) -> dict[str, dict[str, Any]]:
    return {d["metadata"]["name"]: d for d in docs if d["kind"] == kind}


def pod_spec(doc: dict[str, Any]) -> dict[str, Any]:
    if doc["kind"] == "CronJob":
        return dict(doc["spec"]["jobTemplate"]["spec"]["template"]["spec"])
    return dict(doc["spec"]["template"]["spec"])


def containers(docs: list[dict[str, Any]], kinds: tuple[str, ...]) -> list[tuple[str, dict[str, Any]]]:
    return [(d["metadata"]["name"], c) for d in docs if d["kind"] in kinds for c in pod_spec(d)["containers"]]


def config_env(docs: list[dict[str, Any]]) -> dict[str, str]:
    (config,) = [d for d in docs if d["kind"] == "ConfigMap" and d["metadata"]["name"].startswith("tab-env")]
    return dict(config["data"])


@pytest.mark.parametrize("path", ["base", "overlays/sim", "overlays/gpu"])
def test_every_manifest_validates_against_the_kubernetes_schemas(path: str) -> None:
    docs = render(K8S / path)
    skipped = set()
    for doc in docs:
        key = (doc["apiVersion"], doc["kind"])
        if key in CRDS:
            skipped.add(key)
            continue
        kubernetes_validate.validate(doc, KUBERNETES_VERSION, strict=True)
    assert skipped <= CRDS


def test_validation_fails_on_a_broken_manifest() -> None:
    deployment = by_kind(render(K8S / "base"), "Deployment")["vision"]
    deployment["spec"]["template"]["spec"]["containers"][0]["resources"]["requests"]["gpus"] = {"not": "a quantity"}
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(deployment, KUBERNETES_VERSION, strict=True)


def test_gpu_limits_on_the_gpu_services_only(overlay: tuple[str, list[dict[str, Any]]]) -> None:
    name, docs = overlay
    with_gpu = {owner for owner, c in containers(docs, (*WORKLOADS, "Job", "CronJob"))
                if GPU in c.get("resources", {}).get("limits", {})}
    assert with_gpu == ({"vision", "vllm"} if name == "gpu" else set())
    if name == "gpu":
        for service in ("vision", "vllm"):
            spec = pod_spec(by_kind(docs, "Deployment")[service])
            (container,) = spec["containers"]
            assert container["resources"]["limits"][GPU] == 1
            assert spec["nodeSelector"] and any(t["key"] == GPU for t in spec["tolerations"])
        env = {e["name"]: e["value"] for e in pod_spec(by_kind(docs, "Deployment")["vision"])["containers"][0]["env"]}
        assert env["TAB_VISION_DEVICE"] == "cuda"


def test_every_container_has_probes_and_resource_requests(overlay: tuple[str, list[dict[str, Any]]]) -> None:
    _, docs = overlay
    for owner, container in containers(docs, WORKLOADS):
        assert container.get("livenessProbe"), f"{owner}/{container['name']} has no liveness probe"
        assert container.get("readinessProbe"), f"{owner}/{container['name']} has no readiness probe"
    # Jobs run to completion: nothing routes to them, so they get requests but no probes.
    for owner, container in containers(docs, (*WORKLOADS, "Job", "CronJob")):
        requests = container.get("resources", {}).get("requests", {})
        assert {"cpu", "memory"} <= set(requests), f"{owner}/{container['name']} has no resource requests"


def test_the_agents_vision_url_names_the_headless_vision_service(
    overlay: tuple[str, list[dict[str, Any]]], monkeypatch: pytest.MonkeyPatch
) -> None:
    _, docs = overlay
    for key, value in config_env(docs).items():
        monkeypatch.setenv(key, value)
    settings = Settings()
    assert settings.resolve_replicas, "without it the agent would use one vision pod only"
    services = by_kind(docs, "Service")
    deployments = by_kind(docs, "Deployment")
    for urls, headless in ((settings.vision_urls, True), (settings.geometry_urls, False),
                           (settings.vlm_urls, False)):
        for url in urls:
            parts = urlsplit(url)
            service = services.get(str(parts.hostname))
            assert service is not None, f"{url}: no Service named {parts.hostname}"
            assert parts.port in {p["port"] for p in service["spec"]["ports"]}
            if headless:
                assert service["spec"].get("clusterIP") == "None", "vision must be headless to expand replicas"
            labels = deployments[str(parts.hostname)]["spec"]["template"]["metadata"]["labels"]
            assert service["spec"]["selector"].items() <= labels.items()
    redis = urlsplit(settings.redis_url)
    assert redis.hostname in services and redis.port == 6379
    vlm = urlsplit(config_env(docs)["TAB_VLM_BASE_URL"])
    assert vlm.hostname in services, "vlm-proxy's upstream (vlm-server) must exist in every overlay"


def test_shared_data_root_and_disruption_budgets(overlay: tuple[str, list[dict[str, Any]]]) -> None:
    name, docs = overlay
    claims = by_kind(docs, "PersistentVolumeClaim")
    assert claims["tab-data"]["spec"]["accessModes"] == (["ReadWriteMany"] if name == "gpu" else ["ReadWriteOnce"])
    tab = {"agent-api", "agent-worker", "vision", "geometry", "vlm-proxy"}
    for doc in docs:
        if doc["kind"] not in (*WORKLOADS, "CronJob") or doc["metadata"]["name"] not in {*tab, "retention"}:
            continue
        spec = pod_spec(doc)
        claim = {v["name"]: v.get("persistentVolumeClaim", {}).get("claimName") for v in spec["volumes"]}
        mounts = {m["mountPath"]: m["name"] for m in spec["containers"][0]["volumeMounts"]}
        assert claim[mounts["/data"]] == "tab-data", doc["metadata"]["name"]
        assert spec["securityContext"]["fsGroup"] == 10001 and spec["securityContext"]["runAsNonRoot"]
    budgets = by_kind(docs, "PodDisruptionBudget")
    assert set(budgets) == tab
    for service, budget in budgets.items():
        labels = by_kind(docs, "Deployment")[service]["spec"]["template"]["metadata"]["labels"]
        assert budget["spec"]["selector"]["matchLabels"].items() <= labels.items()


def test_keda_scales_workers_and_vision_on_the_queue_saq_fills() -> None:
    docs = render(K8S / "overlays" / "gpu")
    scaled = by_kind(docs, "ScaledObject")
    assert set(scaled) == {"agent-worker", "vision"}
    queue = RedisQueue(Redis.from_url("redis://unused"), name=Settings().queue_name)
    deployments = by_kind(docs, "Deployment")
    redis = by_kind(docs, "Service")["redis"]
    for target, obj in scaled.items():
        spec = obj["spec"]
        assert spec["scaleTargetRef"]["name"] == target and target in deployments
        assert 1 <= spec["minReplicaCount"] < spec["maxReplicaCount"]
        (trigger,) = spec["triggers"]
        assert trigger["type"] == "redis"
        assert trigger["metadata"]["listName"] == queue.namespace("queued")
        host, _, port = trigger["metadata"]["address"].partition(":")
        assert host == f"redis.{redis['metadata']['namespace']}.svc.cluster.local" and port == "6379"
        assert int(trigger["metadata"]["listLength"]) >= 1
    assert not by_kind(render(K8S / "overlays" / "sim"), "ScaledObject"), "a laptop cluster has no KEDA"


def test_images_are_pinned(overlay: tuple[str, list[dict[str, Any]]]) -> None:
    _, docs = overlay
    for owner, container in containers(docs, (*WORKLOADS, "Job", "CronJob")):
        image = container["image"]
        tag = image.rpartition(":")[2] if ":" in image else ""
        assert tag and tag != "latest", f"{owner}: image {image} has no pinned tag"


#: Every TAB Deployment requires and sends the service token; only the agent API reads the API keys.
TOKEN_HOLDERS = {"agent-api", "agent-worker", "vision", "geometry", "vlm-proxy"}
SECRET = "tab-secrets"


def secret_files(doc: dict[str, Any]) -> dict[str, str]:
    """Secret key -> the path its file has in the (first) container, for the volumes of Secret `tab-secrets`."""
    spec = pod_spec(doc)
    volumes = {v["name"]: v["secret"] for v in spec.get("volumes", [])
               if v.get("secret", {}).get("secretName") == SECRET}
    files: dict[str, str] = {}
    for mount in spec["containers"][0].get("volumeMounts", []):
        secret = volumes.get(mount["name"])
        if secret is None:
            continue
        assert not mount.get("subPath"), "a subPath mount never sees an updated Secret (rotation)"
        assert mount.get("readOnly") is True
        assert secret["defaultMode"] == 0o440, "owner and the pod's fsGroup read; nobody writes, others nothing"
        for item in secret["items"]:
            files[item["key"]] = f"{mount['mountPath']}/{item['path']}"
    return files


def assert_secrets_mounted(docs: list[dict[str, Any]]) -> None:
    for doc in docs:
        if doc["kind"] not in (*WORKLOADS, "Job", "CronJob"):
            continue
        name = doc["metadata"]["name"]
        env = {e["name"]: e.get("value") for e in pod_spec(doc)["containers"][0].get("env", [])}
        check_service(name, env, secret_files(doc), holder=name in TOKEN_HOLDERS, keys="api_keys.json")


def test_every_tab_deployment_mounts_the_secret_its_file_variables_name(
    overlay: tuple[str, list[dict[str, Any]]],
) -> None:
    _, docs = overlay
    assert_secrets_mounted(docs)
    assert set(by_kind(docs, "Deployment")) >= TOKEN_HOLDERS
    assert not by_kind(docs, "Secret"), "secrets are created by the operator, never committed"
    assert not SECRET_ENV & set(config_env(docs))
    # The check fails on a Deployment that lost its mount (what the manifests did before).
    broken = copy.deepcopy(docs)
    (container,) = pod_spec(by_kind(broken, "Deployment")["geometry"])["containers"]
    container["volumeMounts"] = [m for m in container["volumeMounts"] if not m["mountPath"].startswith("/run/")]
    with pytest.raises(AssertionError, match="geometry does not mount"):
        assert_secrets_mounted(broken)
