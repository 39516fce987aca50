"""The client and the CLI send the API key of a secure-mode API: from `api_key=` / `--api-key`, else from
`TAB_API_KEY`; against the secure demo stack (secrets from `make secrets`) a command works with the key and is
refused, as the API's `unauthorized` envelope, without it."""

from __future__ import annotations

import json

import httpx
import pytest
from typer.testing import CliRunner

from tab_client import AsyncClient, Client
from tab_client.cli import app
from tests.utils.stack import DemoStack

runner = CliRunner()


def _recording() -> tuple[list[str | None], httpx.MockTransport]:
    seen: list[str | None] = []

    def handle(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("authorization"))
        return httpx.Response(200, json={"data": [], "count": 0, "next_cursor": None})

    return seen, httpx.MockTransport(handle)


def test_sync_client_sends_the_key_from_the_argument_or_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    seen, transport = _recording()
    monkeypatch.setenv("TAB_API_KEY", "tab_from_env")
    with Client("http://api", transport=transport) as client:
        client.request("GET", "/v1/jobs")
    with Client("http://api", transport=transport, api_key="tab_explicit") as client:
        client.request("GET", "/v1/jobs")
    with Client("http://api", transport=transport, api_key="") as client:
        client.request("GET", "/v1/jobs")
    monkeypatch.delenv("TAB_API_KEY")
    with Client("http://api", transport=transport) as client:
        client.request("GET", "/v1/jobs")
    assert seen == ["Bearer tab_from_env", "Bearer tab_explicit", None, None]


async def test_async_client_sends_the_key(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[str | None] = []

    def handle(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("authorization"))
        return httpx.Response(200, json={})

    monkeypatch.setenv("TAB_API_KEY", "tab_from_env")
    async with AsyncClient("http://api", transport=httpx.MockTransport(handle)) as client:
        await client.request("GET", "/v1/jobs")
    async with AsyncClient("http://api", transport=httpx.MockTransport(handle), api_key="tab_explicit") as client:
        await client.request("GET", "/v1/jobs")
    assert seen == ["Bearer tab_from_env", "Bearer tab_explicit"]


@pytest.mark.e2e
def test_cli_uses_the_key_against_a_secure_stack(secure_demo_stack: DemoStack,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    stack = secure_demo_stack
    monkeypatch.delenv("TAB_API_KEY", raising=False)
    args = ["jobs", "show", stack.job_id, "--url", stack.url, "--json"]
    refused = runner.invoke(app, args)
    assert refused.exit_code == 1
    assert json.loads(refused.stdout)["error"]["code"] == "unauthorized"
    wrong = runner.invoke(app, [*args, "--api-key", "tab_not_a_key"])
    assert wrong.exit_code == 1 and json.loads(wrong.stdout)["status"] == 401
    by_flag = runner.invoke(app, [*args, "--api-key", str(stack.api_key)])
    assert by_flag.exit_code == 0, by_flag.output
    assert json.loads(by_flag.stdout)["status"] == "succeeded"
    by_env = runner.invoke(app, args, env={"TAB_API_KEY": str(stack.api_key)})
    assert by_env.exit_code == 0, by_env.output
    assert json.loads(by_env.stdout)["job_id"] == stack.job_id
