"""Grounding jobs on Redis: key names, the state machine, the store and the saq queue."""
