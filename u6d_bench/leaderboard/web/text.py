"""Cleaning what users type (names, descriptions, links) and formatting for the pages."""

from __future__ import annotations

import math
import re
import unicodedata
from datetime import UTC, datetime

from u6d_bench.leaderboard import security


class Rejected(Exception):
    """An upload failed validation: the report goes back to the user."""

    def __init__(self, validation, detail: str) -> None:
        super().__init__(detail)
        self.validation = validation
        self.detail = detail


_CTRL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")


def clean_text(s: str | None, max_len: int, *, one_line: bool = True) -> str:
    """Strip control characters (and newlines for one-line fields); cap the length."""
    s = unicodedata.normalize("NFC", s or "")
    s = security.strip_bidi(_CTRL.sub("", s))
    if one_line:
        s = " ".join(s.split())
    return s.strip()[:max_len]


def clean_link(s: str | None) -> str:
    s = clean_text(s, 500)
    if s and not re.match(r"^https?://[^\s<>\"']+$", s, flags=re.I):
        raise Rejected(None, "the paper/code link must be an http(s):// URL")
    return s


def clean_filename(s: str | None) -> str:
    # display only: never used to build a path
    s = (s or "").replace("\\", "/").rsplit("/", 1)[-1]
    return clean_text(s, 255) or "results.csv"


def _fmt_time(ts: float | None) -> str:
    if ts is None:
        return ""
    return datetime.fromtimestamp(ts, UTC).strftime("%Y-%m-%d %H:%M UTC")


def _fmt_auc(v: float | None) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.2f}"


def _safe_link(s: str) -> str | None:
    return s if re.match(r"^https?://", s or "", flags=re.I) else None
