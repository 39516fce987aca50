"""HTTP layer of the vision service: thin routers over `tab_vision.service`."""
