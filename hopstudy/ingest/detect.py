"""Tell a raw file's kind from its first bytes: 'sheet', 'charger', 'passive' or 'pot'."""

from __future__ import annotations

import re

from hopstudy.errors import HopstudyError
from hopstudy.ingest.stringpot import MAGIC

KINDS = ("sheet", "charger", "passive", "pot")
_RECORD = re.compile(rb"^\$\d+;")


def detect_kind(data: bytes, path: object = "<file>") -> str:
    """The kind of a raw file by content (never by name)."""
    head = data[:8192]
    if head.startswith(MAGIC.encode()):
        return "pot"
    for raw in head.split(b"\n"):
        line = raw.strip(b"\r\x00 \t")
        if not line:
            continue
        if line.startswith(b"@Model") or _RECORD.match(line):
            return "charger"
        break
    from hopstudy.ingest.logview_csv import decode_text, looks_like_logview

    text = decode_text(head)
    if looks_like_logview(text):
        return "charger"
    first = text.lstrip("\ufeff").split("\n", 1)[0]
    columns = {c.strip().strip('"') for c in first.rstrip("\r").split(",")}
    if "experiment_id" in columns:
        return "sheet"
    if {"duration_min"} <= columns and ({"charged_mah"} & columns or {"charger_log"} & columns):
        return "passive"
    raise HopstudyError(f"{path}:1: cannot tell what kind of raw file this is (give --kind sheet|charger|passive|pot)")


def check_kind(kind: str) -> str:
    if kind not in KINDS:
        raise HopstudyError(f"unknown kind {kind!r}: use one of {', '.join(KINDS)}")
    return kind
