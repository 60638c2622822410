"""Tokens, signed cookies, CSRF, rate limiting, CSV-injection guard.

Everything a user sends is treated as data: no file path is ever built from it (files are
named by SHA-256), HTML is autoescaped by Jinja2, CSV cells are defused here.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import re
import secrets
import threading
import time

TOKEN_PREFIX = "u6d_"


def new_token() -> str:
    """A fresh API token: 256 random bits, URL-safe, recognisable by its prefix."""
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """SHA-256 hex of a token (tokens are random, so no salt or slow hash is needed)."""
    return hashlib.sha256(token.encode("utf-8", "replace")).hexdigest()


def tokens_equal(a: str, b: str) -> bool:
    """Constant-time comparison of two strings."""
    return hmac.compare_digest(a.encode("utf-8", "replace"), b.encode("utf-8", "replace"))


def sign(secret: bytes, value: str, purpose: str) -> str:
    """``value.signature``: an HMAC-SHA256 of the value, tied to one purpose."""
    mac = hmac.new(secret, f"{purpose}\x00{value}".encode(), hashlib.sha256).digest()
    return value + "." + base64.urlsafe_b64encode(mac).decode().rstrip("=")


def unsign(secret: bytes, signed: str | None, purpose: str, max_age_s: float | None = None):
    """The value of ``sign(...)`` if the signature is right (and fresh), else None.

    A value made by :func:`make_session` carries its issue time as the last ``:`` field.
    """
    if not signed or "." not in signed or len(signed) > 1000:
        return None
    value = signed.rsplit(".", 1)[0]
    if not tokens_equal(sign(secret, value, purpose), signed):
        return None
    if max_age_s is not None:
        try:
            issued = float(value.rsplit(":", 1)[1])
        except (IndexError, ValueError):
            return None
        if time.time() - issued > max_age_s:
            return None
    return value


def make_session(secret: bytes, session_id: str) -> str:
    """The session cookie: a server-side session's id (``web_sessions``), signed."""
    return sign(secret, session_id, "session")


def session_id(secret: bytes, cookie: str | None) -> str | None:
    """The server-side session id a cookie names (None if the signature is wrong)."""
    return unsign(secret, cookie, "session")


def new_csrf_cookie() -> str:
    return secrets.token_urlsafe(24)


def csrf_field(secret: bytes, cookie: str, session: str | None = None) -> str:
    """The hidden form value that goes with a CSRF cookie (signed double submit), bound
    to the login session (a form rendered before login, or for another session, fails)."""
    return sign(secret, f"{cookie}|{session or ''}", "csrf").rsplit(".", 1)[1]


def csrf_ok(secret: bytes, cookie: str | None, field: str | None,
            session: str | None = None) -> bool:
    if not cookie or not field or len(cookie) > 200:
        return False
    return tokens_equal(csrf_field(secret, cookie, session), field)


_FORMULA_START = ("=", "+", "-", "@", "\t", "\r", "|", "%")
#: a formula start right after a delimiter a spreadsheet may split on (, ; tab)
_FORMULA_AFTER_DELIM = re.compile(r"([,;\t])(?=[=+\-@|%])")
#: bidirectional controls (embedding, override, isolate): they reorder displayed text
BIDI = re.compile("[\u202a-\u202e\u2066-\u2069\u200e\u200f\u061c]")
#: look-alikes of Latin letters and digits (Cyrillic, Greek, a few symbols): a small part
#: of Unicode's confusables table, enough for team names
_HOMOGLYPHS = str.maketrans({
    "а": "a", "в": "b", "е": "e", "ё": "e", "к": "k", "м": "m", "н": "h", "о": "o",
    "р": "p", "с": "c", "т": "t", "у": "y", "х": "x", "і": "i", "ї": "i", "ј": "j",
    "ѕ": "s", "ԁ": "d", "ɡ": "g", "ո": "n", "ս": "u", "α": "a", "β": "b", "ε": "e",
    "ι": "i", "κ": "k", "ν": "v", "ο": "o", "ρ": "p", "τ": "t", "υ": "u", "χ": "x",
    "0": "o", "1": "l", "|": "l", "5": "s", "ı": "i", "ℓ": "l", "ⅰ": "i",
})


def csv_cell(value) -> str:
    """A value safe to put in a CSV that a spreadsheet will open.

    Text starting with ``= + - @ | %`` or a tab / CR is prefixed with ``'`` (OWASP's CSV
    injection advice), so that ``=HYPERLINK(...)`` in a method name stays text. Numbers
    pass unchanged (a negative number is data, not a formula).
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value) if isinstance(value, float) else str(value)
    text = str(value)
    text = _FORMULA_AFTER_DELIM.sub(r"\1'", text)
    if text.startswith(_FORMULA_START):
        return "'" + text
    return text


def strip_bidi(text: str) -> str:
    """``text`` without bidirectional control characters (U+202A-E, U+2066-9, marks)."""
    return BIDI.sub("", text)


#: characters that draw nothing but are not Unicode format characters (Cf): the Hangul
#: fillers and the blank Braille pattern, favourites for "empty" names
_BLANKS = "\u115f\u1160\u3164\uffa0\u2800"


def strip_invisible(text: str) -> str:
    """``text`` without the characters that draw nothing: Unicode format characters (Cf:
    zero-width space, joiners, word joiner, BOM, soft hyphen, bidi controls...) and the
    blank letters of :data:`_BLANKS`. Two names that differ only by them look the same;
    a name made only of them looks empty."""
    import unicodedata

    return "".join(c for c in text
                   if unicodedata.category(c) != "Cf" and c not in _BLANKS)


def skeleton(name: str) -> str:
    """A name reduced to what it looks like (after Unicode TR39's idea of a skeleton):
    compatibility forms folded, accents and invisible characters dropped, case folded,
    common look-alike letters mapped to Latin, separators ignored. Two names with equal
    skeletons are confusable ("alpha", "ALPHA", "аlpha" with a Cyrillic a, "a l p h a")."""
    import unicodedata

    s = unicodedata.normalize("NFKD", name)
    s = "".join(c for c in s if not unicodedata.combining(c)
                and unicodedata.category(c) not in ("Cf", "Zs", "Pd", "Pc", "Po"))
    s = s.casefold().translate(_HOMOGLYPHS)
    s = s.replace("rn", "m").replace("vv", "w")
    return s


class RateLimiter:
    """Token bucket per key (an API token's id): ``per_minute`` sustained, ``burst`` at once.

    In-process: each web-server process keeps its own buckets (document: with N server
    processes the effective limit is N times higher).
    """

    def __init__(self, per_minute: int, burst: int) -> None:
        self.rate = per_minute / 60.0
        self.burst = float(max(burst, 1))
        self._buckets: dict[object, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def hit(self, key, cost: float = 1.0) -> float:
        """Spend ``cost``; returns 0 if allowed, else the seconds to wait."""
        now = time.monotonic()
        with self._lock:
            level, last = self._buckets.get(key, (self.burst, now))
            level = min(self.burst, level + (now - last) * self.rate)
            if level >= cost:
                self._buckets[key] = (level - cost, now)
                return 0.0
            self._buckets[key] = (level, now)
            return (cost - level) / self.rate if self.rate > 0 else 60.0
