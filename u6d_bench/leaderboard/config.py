"""Settings of one leaderboard deployment (web server and workers share them)."""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path

#: default upload size limit (the compressed size of what the client sends)
DEFAULT_MAX_UPLOAD_BYTES = 200 * 1024 * 1024


@dataclass(frozen=True)
class Settings:
    """Where a leaderboard keeps its state and how it protects itself.

    Parameters
    ----------
    data_dir : Path
        Holds the SQLite file (default database), the submitted files (content-addressed,
        ``submissions/sha256/..``), the registered bundles (``bundles/<sha256>.u6d``) and the
        secret that signs cookies.
    db_url : str or None
        SQLAlchemy URL; None means ``sqlite:///<data_dir>/leaderboard.sqlite``.
    max_upload_bytes : int
        Largest accepted request body (bytes); bigger uploads get HTTP 413.
    max_csv_bytes : int
        Largest accepted CSV after gunzip (guards against gzip bombs).
    rate_per_minute, rate_burst : int
        Per-token request budget (token bucket); over it -> HTTP 429.
    lease_s : float
        A job whose worker sent no heartbeat for this long is considered crashed and is
        claimed again.
    max_attempts : int
        A job interrupted this many times is marked failed instead of retried forever.
    quota_per_day : int
        Default submissions per team per split per 24 h on splits whose GT is hidden
        (private and deleted ones included; ``Split.quota_per_day`` overrides it).
    anon_rate_per_minute, anon_burst : int
        Per-client-address budget of requests without a token (pages, charts); a chart
        drawn afresh costs ``chart_cost`` of it.
    upload_timeout_s : float
        Most seconds spent receiving and inflating one upload.
    validation_timeout_s : float
        Most seconds spent checking one upload; past it the upload is refused with an
        error that says so (a file of millions of malformed lines).
    max_gzip_ratio : float
        A gzip upload may inflate to at most this many times its compressed size (plus
        ``GZIP_SLACK_BYTES``); past it the upload is refused at once as a gzip bomb,
        long before ``max_csv_bytes`` is written to disk.
    public_url : str or None
        The URL users see (behind a reverse proxy), used in the links the API returns.
    secure_cookies : bool
        Mark cookies ``Secure`` (set when served over HTTPS).
    images : tuple of (split, root)
        Splits whose images are public, with the dataset folder each bundle was built
        from: their submission pages show worst-case overlays (estimates only; never on
        hidden-GT splits). See :func:`parse_images`.
    """

    data_dir: Path
    db_url: str | None = None
    max_upload_bytes: int = DEFAULT_MAX_UPLOAD_BYTES
    max_csv_bytes: int = 5 * DEFAULT_MAX_UPLOAD_BYTES
    rate_per_minute: int = 120
    rate_burst: int = 60
    lease_s: float = 60.0
    max_attempts: int = 3
    quota_per_day: int = 5
    anon_rate_per_minute: int = 600
    anon_burst: int = 300
    chart_cost: float = 10.0
    upload_timeout_s: float = 300.0
    validation_timeout_s: float = 60.0
    max_gzip_ratio: float = 50.0
    public_url: str | None = None
    secure_cookies: bool = False
    images: tuple = ()
    secret: bytes = field(default=b"", repr=False)

    @classmethod
    def from_env(cls, environ=None) -> Settings:
        """Settings from ``U6D_LEADERBOARD_*`` variables (what ``serve --workers N`` sets
        for its processes): ``_DATA``, ``_DB``, ``_MAX_UPLOAD`` (bytes; the CSV limit is 5x),
        ``_RATE`` (per token a minute), ``_QUOTA`` (per team, split and 24 h),
        ``_PUBLIC_URL``, ``_SECURE_COOKIES``; ``U6D_LB_IMAGES`` (``"split=/root;split2=/root2"``,
        :func:`parse_images`); the secret as :func:`load_secret` says."""
        env = os.environ if environ is None else environ
        kw: dict = {}
        if env.get("U6D_LEADERBOARD_MAX_UPLOAD"):
            kw["max_upload_bytes"] = int(env["U6D_LEADERBOARD_MAX_UPLOAD"])
            kw["max_csv_bytes"] = 5 * kw["max_upload_bytes"]
        if env.get("U6D_LEADERBOARD_RATE"):
            kw["rate_per_minute"] = int(env["U6D_LEADERBOARD_RATE"])
        if env.get("U6D_LEADERBOARD_QUOTA"):
            kw["quota_per_day"] = int(env["U6D_LEADERBOARD_QUOTA"])
        kw["public_url"] = env.get("U6D_LEADERBOARD_PUBLIC_URL") or None
        kw["secure_cookies"] = bool(env.get("U6D_LEADERBOARD_SECURE_COOKIES"))
        kw["images"] = parse_images((env.get("U6D_LB_IMAGES") or "").split(";"))
        return make_settings(env.get("U6D_LEADERBOARD_DATA"), env.get("U6D_LEADERBOARD_DB"),
                             **kw)

    def images_root(self, split: str) -> Path | None:
        """The public dataset folder of ``split``, or None (its images are not public)."""
        return next((Path(r) for s, r in self.images if s == split), None)

    @property
    def database_url(self) -> str:
        if self.db_url:
            return self.db_url
        return f"sqlite:///{(self.data_dir / 'leaderboard.sqlite').resolve()}"

    @property
    def blob_dir(self) -> Path:
        return self.data_dir / "submissions"

    @property
    def bundle_dir(self) -> Path:
        return self.data_dir / "bundles"

    @property
    def tmp_dir(self) -> Path:
        return self.data_dir / "tmp"


def parse_images(items) -> tuple:
    """``["split=/root", ...]`` -> ``(("split", "/root"), ...)`` (empty items skipped)."""
    from u6d_bench.errors import U6DError

    out = []
    for item in items:
        item = str(item).strip()
        if not item:
            continue
        split, sep, root = item.partition("=")
        if not sep or not split.strip() or not root.strip():
            raise U6DError(f"cannot read the public images {item!r}",
                           hint="write SPLIT=ROOT, e.g. ycbv-test=/data/bop/ycbv "
                                "(U6D_LB_IMAGES separates them with ';').")
        out.append((split.strip(), str(Path(root.strip()).expanduser())))
    return tuple(out)


def load_secret(data_dir: Path) -> bytes:
    """The key that signs session and CSRF cookies.

    ``$U6D_LEADERBOARD_SECRET`` wins (set the same value on every web server behind a load
    balancer); otherwise a random key is created once in ``<data_dir>/secret.key`` (mode 600).
    """
    env = os.environ.get("U6D_LEADERBOARD_SECRET")
    if env:
        return env.encode()
    path = data_dir / "secret.key"
    try:
        return path.read_bytes().strip()
    except FileNotFoundError:
        pass
    data_dir.mkdir(parents=True, exist_ok=True)
    key = secrets.token_hex(32).encode()
    tmp = path.with_name(f"secret.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key)
    try:
        os.link(tmp, path)  # first writer wins when two processes start together
    except FileExistsError:
        pass
    os.unlink(tmp)
    return path.read_bytes().strip()


def _private(data_dir: Path, *, sqlite: bool) -> None:
    """Owner-only modes on what the service writes (the bundles hold the GT, the database
    the token hashes): 0700 folders; the SQLite file is made 0600 before SQLite opens it
    (its -wal and -shm files take the same mode); uploads are made 0600 by mkstemp."""
    db = data_dir / "leaderboard.sqlite"
    if sqlite and not db.exists():
        os.close(os.open(db, os.O_WRONLY | os.O_CREAT, 0o600))
    for p in (data_dir, data_dir / "submissions", data_dir / "bundles", data_dir / "tmp"):
        try:
            os.chmod(p, 0o700)
        except OSError:
            pass
    for f in data_dir.glob("leaderboard.sqlite*"):
        try:
            os.chmod(f, 0o600)
        except OSError:
            pass


def make_settings(data_dir: str | Path | None = None, db_url: str | None = None, **kw) -> Settings:
    """Settings with the data directory created and the secret loaded.

    ``data_dir`` None -> ``$U6D_DATA`` or ``~/.u6d``, plus ``leaderboard/``.
    """
    if data_dir is None:
        base = Path(os.environ.get("U6D_DATA", Path.home() / ".u6d"))
        data_dir = base / "leaderboard"
    data_dir = Path(data_dir).expanduser()
    data_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    for sub in ("submissions", "bundles", "tmp"):
        (data_dir / sub).mkdir(exist_ok=True, mode=0o700)
    _private(data_dir, sqlite=db_url is None)
    secret = kw.pop("secret", None) or load_secret(data_dir)
    return Settings(data_dir=data_dir, db_url=db_url, secret=secret, **kw)
