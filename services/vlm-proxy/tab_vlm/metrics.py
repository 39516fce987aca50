"""Prometheus totals of model use, summed over every call the proxy made (per-response figures are in accounting)."""

from __future__ import annotations

from prometheus_client import Counter, Gauge, Histogram

MODEL_CALLS = Counter("tab_vlm_model_calls_total", "VLM calls made", ["kind"])
IMAGES = Counter("tab_vlm_images_total", "Images sent to the VLM", ["kind"])
TOKENS = Counter("tab_vlm_tokens_total", "Tokens reported by the VLM server", ["kind", "type"])
ANSWERS = Counter("tab_vlm_answers_total", "Answers by parse status", ["kind", "status"])
RETRIES = Counter("tab_vlm_parse_retries_total", "Extra calls after an unparseable reply", ["kind"])
FAILURES = Counter("tab_vlm_backend_failures_total", "Calls that found the VLM down or too slow", ["kind"])
CALL_SECONDS = Histogram(
    "tab_vlm_call_seconds", "Latency of one VLM call", ["kind"],
    buckets=(0.05, 0.1, 0.25, 0.5, 1, 2, 5, 10, 30, 60, 120),
)
IN_FLIGHT = Gauge("tab_vlm_calls_in_flight", "VLM calls in flight now")

__all__ = ["ANSWERS", "CALL_SECONDS", "FAILURES", "IMAGES", "IN_FLIGHT", "MODEL_CALLS", "RETRIES", "TOKENS"]
