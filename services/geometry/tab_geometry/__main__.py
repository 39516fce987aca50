"""`python -m tab_geometry`: serve the geometry service."""

from __future__ import annotations

from tab_common.server import serve
from tab_geometry.config import Settings
from tab_geometry.main import SERVICE, create_app


def main() -> None:
    settings = Settings()
    serve(create_app(settings), settings, SERVICE)


if __name__ == "__main__":
    main()
