"""The routers of the vlm-proxy, gathered for `create_app`."""

from tab_vlm.api.routes import chat, judgments

routers = [judgments.router, chat.router]

__all__ = ["routers"]
