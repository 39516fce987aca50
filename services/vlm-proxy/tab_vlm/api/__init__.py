"""HTTP layer of the vlm-proxy: thin routers over `tab_vlm.service.VLMService`."""
