"""Contracts of the TAB grounding service: every cross-process request and response, versioned under /v1.

One module per service contract; nothing here holds logic beyond field validation.
"""

API_VERSION = "v1"

__all__ = ["API_VERSION"]
