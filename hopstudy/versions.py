"""Stored protocol versions of one design: which versions' experiments measure the same conditions.

A protocol version is its file's content, so a corrected title or note is a new version with new
condition ids. Two versions have the same design when they have the same condition codes with the same
physical values per code; their experiments are then pooled by code. Pure functions over condition rows
(mappings or a DataFrame's records), light enough for the CLI's start-up.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

DESIGN_COLUMNS = ("foot_radius_m", "extension_gain", "extension_stiffness_n_per_m", "controller", "ad_gain",
                  "ad_coefficient_kg_per_s")

Design = dict[str, tuple]


def _plain(value: Any) -> Any:
    if value is None or repr(value) == "<NA>" or (isinstance(value, float) and math.isnan(value)):
        return None
    return value if isinstance(value, str) else float(value)


def design_of(conditions: Iterable[Mapping[str, Any]]) -> Design:
    """Condition code -> its physical values."""
    return {str(c["code"]): tuple(_plain(c[k]) for k in DESIGN_COLUMNS) for c in conditions}


def _some(codes: Sequence[str]) -> str:
    return ", ".join(codes[:3]) + (", ..." if len(codes) > 3 else "")


def other_design(theirs: Design, ours: Design) -> str:
    """Why a version's design is not this one, in a few words."""
    extra, missing = sorted(set(theirs) - set(ours)), sorted(set(ours) - set(theirs))
    if extra or missing:
        parts = ([f"{len(extra)} condition(s) not in this design ({_some(extra)})"] if extra else []) + (
            [f"{len(missing)} of this design's condition(s) missing ({_some(missing)})"] if missing else [])
        return "another design: " + ", ".join(parts)
    differs = sorted(code for code in ours if theirs[code] != ours[code])
    return f"another design: same condition codes, other physical values for {len(differs)} ({_some(differs)})"


def same_design(target: Sequence[Mapping[str, Any]], versions: Mapping[str, Sequence[Mapping[str, Any]]]
                ) -> tuple[list[str], dict[str, str]]:
    """The versions (in the given order) whose design is the target conditions' design, and the map from
    each of their condition ids, and the target's own, to the target's condition id of the same code."""
    ours = design_of(target)
    by_code = {str(c["code"]): str(c["condition_id"]) for c in target}
    onto = {str(c["condition_id"]): str(c["condition_id"]) for c in target}
    same = [pid for pid, conds in versions.items() if design_of(conds) == ours]
    for pid in same:
        onto.update({str(c["condition_id"]): by_code[str(c["code"])] for c in versions[pid]})
    return same, onto
