"""Offline replay (docs/method.md §9): a log, an angle CSV or a .mot through the estimator."""

from myoarm.host.replay.pipeline import (
    MAX_RATE_HZ,
    ReplayExtras,
    Source,
    as_source,
    choose_rate,
    estimate_with_gaps,
    load_source,
    offline_motion,
    replay,
)

__all__ = [
    "MAX_RATE_HZ",
    "ReplayExtras",
    "Source",
    "as_source",
    "choose_rate",
    "estimate_with_gaps",
    "load_source",
    "offline_motion",
    "replay",
]
