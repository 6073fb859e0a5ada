"""The offline HTML viewer: a page that animates a plan or an execution (`eval.viewer.page`)."""

from eval.viewer.page import (
    DEFAULT_RATE_HZ,
    FrameMetrics,
    Motion,
    frame_metrics,
    load_motion,
    write_view,
)

__all__ = [
    "DEFAULT_RATE_HZ",
    "FrameMetrics",
    "Motion",
    "frame_metrics",
    "load_motion",
    "write_view",
]
