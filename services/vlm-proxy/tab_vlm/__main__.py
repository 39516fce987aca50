"""`python -m tab_vlm` / `tab-vlm-proxy`: serve the vlm-proxy on TAB_VLM_HOST:TAB_VLM_PORT (default 8003)."""

from tab_common.server import serve
from tab_vlm.config import Settings
from tab_vlm.main import create_app


def main() -> None:
    settings = Settings()
    serve(create_app(settings), settings, "vlm-proxy")


if __name__ == "__main__":
    main()
