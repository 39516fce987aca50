"""`python -m tab_vision` / `tab-vision`: serve the vision API."""

from __future__ import annotations

from tab_common.server import serve
from tab_vision.config import Settings
from tab_vision.main import create_app


def main() -> None:
    settings = Settings()
    serve(create_app(settings), settings, "vision")


if __name__ == "__main__":
    main()
