"""Routers of the vision service, one module per endpoint family."""
