"""The rule both deployments (Compose, Kubernetes) must follow for the secrets, checked per service."""

from __future__ import annotations

SECRET_ENV = {"TAB_SERVICE_TOKEN", "TAB_AGENT_API_KEYS"}


def check_service(name: str, env: dict[str, object], files: dict[str, str], *, holder: bool, keys: str) -> None:
    """A token holder mounts the token where TAB_SERVICE_TOKEN_FILE points; only agent-api mounts the keys
    (secret `keys`) where TAB_AGENT_API_KEYS_FILE points; nobody has a secret in its environment.

    `files`: secret name -> path of its file in the container.
    """
    assert not SECRET_ENV & set(env), f"{name}: a secret in its environment"
    if not holder:
        assert not files and "TAB_SERVICE_TOKEN_FILE" not in env, f"{name} needs no secret"
        return
    assert "service_token" in files, f"{name} does not mount the service token"
    assert env.get("TAB_SERVICE_TOKEN_FILE") == files["service_token"], name
    assert files["service_token"].startswith("/run/secrets/"), name
    if name == "agent-api":
        assert env.get("TAB_AGENT_API_KEYS_FILE") == files[keys]
    else:
        assert keys not in files and "TAB_AGENT_API_KEYS_FILE" not in env, f"{name} sees the API keys"
