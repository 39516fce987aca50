"""The agent's routers, gathered once: `ROUTERS` need the caller's API key; `PUBLIC_ROUTERS` serve only files
that hold no tenant's data (the viewer's pages and scripts, which then call the API with the user's key)."""

from tab_agent.api.routes import ground, jobs, scenes, viewer

ROUTERS = (ground.router, jobs.router, scenes.router)
PUBLIC_ROUTERS = (viewer.router,)

__all__ = ["PUBLIC_ROUTERS", "ROUTERS"]
