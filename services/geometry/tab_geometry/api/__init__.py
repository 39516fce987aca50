"""HTTP layer of the geometry service: thin routers over `tab_geometry.service`."""
