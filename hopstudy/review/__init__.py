"""Reviewing detected jumps: decisions (accept / reject with a reason) kept with who, when and the
hash of the signal judged, and the data the review page shows."""

from hopstudy.review.decisions import (
    Decision,
    UnflaggedAccepted,
    accept,
    accept_unflagged,
    decision_history,
    jump_trace,
    reject,
    review_progress,
    review_queue,
)

__all__ = [
    "Decision",
    "UnflaggedAccepted",
    "accept",
    "accept_unflagged",
    "decision_history",
    "jump_trace",
    "reject",
    "review_progress",
    "review_queue",
]
