"""Loads the configured backends once per process and answers which one serves a request."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import cast

from tab_common.checkpoints import CheckpointError
from tab_common.errors import InvalidInput, Unavailable
from tab_schemas.vision import BackendInfo, BackendList
from tab_vision.backends.base import Backend, BackendKind, Detector, PointSegmenter, TextSegmenter
from tab_vision.backends.oracle import OracleBackend, OracleConfig
from tab_vision.config import Settings

log = logging.getLogger(__name__)

KINDS: tuple[BackendKind, ...] = ("segment", "segment_points", "detect")


@dataclass
class BackendState:
    """A configured backend: loaded (with its warm-up time) or failed with the reason."""

    name: str
    backend: Backend | None = None
    error: str | None = None
    load_s: float = 0.0
    warm: bool = False


def oracle_config(settings: Settings) -> OracleConfig:
    s = settings
    return OracleConfig(
        profile=s.oracle_profile, seed=s.oracle_seed, mask_px=s.oracle_mask_px, spill_px=s.oracle_spill_px,
        miss_rate=s.oracle_miss_rate,
        false_positive_rate=s.oracle_false_positive_rate, score=s.oracle_score,
        false_positive_score=s.oracle_false_positive_score, score_jitter=s.oracle_score_jitter,
        min_pixels=s.oracle_min_pixels, batch_cost_s=s.oracle_batch_cost_s, frame_cost_s=s.oracle_frame_cost_s,
        head_frame_cost_s=s.oracle_head_frame_cost_s,
    )


def build_backend(name: str, settings: Settings) -> Backend:
    """Instantiate (and load the weights of) one backend by name."""
    if name == "oracle":
        return OracleBackend(oracle_config(settings))
    from tab_vision.backends.hf import MODEL_BACKENDS
    from tab_vision.backends.loader import resolve_placement

    source = getattr(settings, f"{name}_model")
    return MODEL_BACKENDS[name](
        source, resolve_placement(settings.device, settings.dtype), dedupe_iou=settings.dedupe_iou,
        mask_threshold=settings.mask_threshold, local_files_only=settings.local_files_only,
    )


@dataclass
class BackendRegistry:
    settings: Settings
    states: dict[str, BackendState] = field(default_factory=dict)

    def load(self) -> None:
        """Load and warm every configured backend; a failure is recorded (and /readyz says so), not raised."""
        for name in self.settings.backends:
            state = BackendState(name)
            start = time.perf_counter()
            try:
                state.backend = build_backend(name, self.settings)
                if self.settings.warmup:
                    state.backend.warmup()
                state.warm = True
            except CheckpointError as exc:  # a wrong folder: its one-line reason, no traceback
                log.error("backend %s cannot load: %s", name, exc)
                state.error = str(exc)
            except Exception as exc:  # any load failure must keep the replica up and reported
                log.exception("backend %s failed to load", name)
                state.error = f"{type(exc).__name__}: {exc}"
            state.load_s = time.perf_counter() - start
            self.states[name] = state

    def add(self, backend: Backend) -> None:
        """Register an already built backend (tests, benchmarks)."""
        self.states[backend.name] = BackendState(backend.name, backend=backend, warm=True)

    def default(self, kind: BackendKind) -> str | None:
        configured = {"segment": self.settings.default_segment, "segment_points": self.settings.default_points,
                      "detect": self.settings.default_detect}[kind]
        if configured:
            return configured
        for state in self.states.values():
            if state.backend is not None and kind in state.backend.kinds:
                return state.name
        return None

    def get(self, kind: BackendKind, name: str | None) -> Backend:
        """The backend serving `kind`: 422 unknown_backend if none by that name serves it, 503 if it failed."""
        chosen = name or self.default(kind)
        state = self.states.get(chosen or "")
        if state is None or (state.backend is not None and kind not in state.backend.kinds):
            serving = [s.name for s in self.states.values() if s.backend is not None and kind in s.backend.kinds]
            raise InvalidInput(f"no backend {chosen!r} for {kind}", code="unknown_backend",
                               details={"backend": chosen, "available": serving})
        if state.backend is None:
            raise Unavailable(f"backend {chosen} failed to load: {state.error}", details={"backend": chosen})
        return state.backend

    def segmenter(self, name: str | None) -> TextSegmenter:
        return cast(TextSegmenter, self.get("segment", name))

    def pointer(self, name: str | None) -> PointSegmenter:
        return cast(PointSegmenter, self.get("segment_points", name))

    def detector(self, name: str | None) -> Detector:
        return cast(Detector, self.get("detect", name))

    def info(self) -> BackendList:
        data = []
        for state in self.states.values():
            b = state.backend
            if b is None:
                continue
            data.extend(BackendInfo(name=state.name, kind=kind, model=b.model_id, identity=b.identity,
                                    device=b.device, dtype=b.dtype, ready=state.warm) for kind in b.kinds)
        return BackendList(data=data, default_segment=self.default("segment"),
                           default_points=self.default("segment_points"), default_detect=self.default("detect"))


__all__ = ["KINDS", "BackendRegistry", "BackendState", "build_backend", "oracle_config"]
