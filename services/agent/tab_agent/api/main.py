"""The agent's routers, gathered once."""

from tab_agent.api.routes import ground, jobs, scenes

ROUTERS = (ground.router, jobs.router, scenes.router)

__all__ = ["ROUTERS"]
