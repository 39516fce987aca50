"""HTTP layer of the agent: thin routers over `tab_agent.jobs`, `tab_agent.scenes` and `tab_agent.job_artifacts`."""
