"""`python -m tab_agent` / `agent-api`: serve the agent's public API with uvicorn."""

from __future__ import annotations

from tab_agent.config import Settings
from tab_agent.main import create_app
from tab_common.server import serve


def main() -> None:
    settings = Settings()
    serve(create_app(settings), settings, "agent")


if __name__ == "__main__":
    main()
