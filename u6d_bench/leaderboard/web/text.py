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
    """Strip control characters (and newlines for one-line fields); cap the length.

    One-line fields (method names, links, metadata) also lose the characters that draw
    nothing (:func:`~u6d_bench.leaderboard.security.strip_invisible`: zero-width ones,
    joiners, Hangul fillers...), so that two names cannot differ by them alone and a name
    made only of them is empty (and refused where a name is required)."""
    s = unicodedata.normalize("NFC", s or "")
    s = security.strip_bidi(_CTRL.sub("", s))
    if one_line:
        s = " ".join(security.strip_invisible(s).split())
    return s.strip()[:max_len]


def clean_link(s: str | None) -> str:
    s = clean_text(s, 500)
    if s and not re.match(r"^https?://[^\s<>\"']+$", s, flags=re.I):
        raise Rejected(None, "the paper/code link must be an http(s):// URL")
    return s


#: optional method metadata: field -> (label, max length, choices or None: free text)
META = {
    "authors": ("Authors", 500, None),
    "publication": ("Publication (URL or citation)", 500, None),
    "modality": ("Input modality", 10, {"rgb": "RGB", "depth": "depth", "rgbd": "RGB-D"}),
    "training_data": ("Training data", 10,
                      {"synthetic": "synthetic", "real": "real", "both": "synthetic and real"}),
    "detections": ("Detections or masks used", 500, None),
    "hardware": ("Hardware", 200, None),
}


def clean_meta(fields: dict[str, str | None] | None) -> dict[str, str]:
    """The method metadata of an upload, cleaned like the other text (control and bidi
    characters stripped, one line, capped); empty fields left out. A choice field out of
    its choices is Rejected, naming them."""
    out = {}
    for key, (label, max_len, choices) in META.items():
        v = clean_text((fields or {}).get(key), max_len)
        if not v:
            continue
        if choices is not None:
            v = v.lower()
            if v not in choices:
                raise Rejected(None, f"{label.lower()} must be one of "
                               + ", ".join(choices) + f" (got {v[:20]!r})")
        out[key] = v
    return out


def meta_rows(meta_json: str | None) -> list[tuple[str, str]]:
    """``[(label, text)]`` of a submission's stored metadata, in :data:`META`'s order."""
    import json

    try:
        meta = json.loads(meta_json or "{}")
    except ValueError:
        return []
    if not isinstance(meta, dict):
        return []
    rows = []
    for key, (label, _, choices) in META.items():
        v = meta.get(key)
        if isinstance(v, str) and v:
            rows.append((label, (choices or {}).get(v, v)))
    return rows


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
