"""`python -m tab_sim.vlm --port 8010`: serve the simulated VLM (a test double) over the data root's scenes."""

from __future__ import annotations

import argparse
from pathlib import Path

import uvicorn

from tab_sim.vlm.app import create_app
from tab_sim.vlm.config import SimVLMSettings


def main() -> None:
    parser = argparse.ArgumentParser(description="Simulated VLM (OpenAI protocol, answers from ground truth).")
    parser.add_argument("--host", default=None)
    parser.add_argument("--port", type=int, default=None)
    parser.add_argument("--data-dir", type=Path, default=None)
    args = parser.parse_args()
    overrides = {k: v for k, v in {"host": args.host, "port": args.port, "data_dir": args.data_dir}.items() if v}
    settings = SimVLMSettings(**overrides)
    print(f"simulated VLM (test double) on http://{settings.host}:{settings.port}/v1, data {settings.data_dir}")
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="warning")


if __name__ == "__main__":
    main()
