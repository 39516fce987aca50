"""One router per resource: ground, jobs, scenes."""
