"""vlm-proxy: the paper's prompts, calls to a VLM backend, and answers parsed into typed results."""

__version__ = "0.1.0"
