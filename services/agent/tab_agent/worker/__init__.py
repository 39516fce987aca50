"""The agent-worker process: saq worker that runs grounding jobs (`python -m tab_agent.worker`)."""
