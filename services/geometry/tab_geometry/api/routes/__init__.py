"""One router per operation, all under /v1."""
