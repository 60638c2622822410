"""Engines and sessions for SQLite (default, zero set-up) and PostgreSQL."""

from __future__ import annotations

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

from u6d_bench.errors import U6DError


def make_engine(url: str, *, busy_timeout_s: float = 60.0, **pool) -> Engine:
    """An engine for ``url``; SQLite gets WAL, a busy timeout and foreign keys.

    Several processes (web server, workers) share one SQLite file: WAL lets readers run
    while one writer commits, and the busy timeout (``busy_timeout_s``) makes writers wait
    instead of failing. ``pool``: SQLAlchemy pool arguments (``pool_size``,
    ``max_overflow``, ``pool_timeout``) over the defaults (PostgreSQL 10 + 20 overflow,
    SQLite 5 + 10; a checkout waits 10 s, then the request answers 503).
    """
    pool = {"pool_timeout": 10, **pool}
    if url.startswith("postgresql://"):
        url = "postgresql+psycopg://" + url[len("postgresql://") :]
    try:
        if url.startswith("sqlite"):
            if url in ("sqlite://", "sqlite:///:memory:"):
                pool = {}  # one connection per thread (SingletonThreadPool): no queue
            engine = create_engine(url, connect_args={"timeout": busy_timeout_s,
                                                      "check_same_thread": False}, **pool)
            busy_ms = int(busy_timeout_s * 1000)

            @event.listens_for(engine, "connect")
            def _sqlite_pragmas(dbapi_conn, _record):
                cur = dbapi_conn.cursor()
                cur.execute("PRAGMA journal_mode=WAL")
                cur.execute(f"PRAGMA busy_timeout={busy_ms}")
                cur.execute("PRAGMA foreign_keys=ON")
                cur.close()

            return engine
        return create_engine(url, pool_pre_ping=True,
                             **{"pool_size": 10, "max_overflow": 20, **pool})
    except Exception as e:  # bad URL, missing driver
        raise U6DError(
            f"cannot use database URL {url.split('@')[-1]!r}: {e}",
            hint="use sqlite:///PATH or postgresql+psycopg://USER:PASS@HOST/DB "
            "(pip install 'u6d-bench[leaderboard]' for the driver)",
        ) from e


def make_sessionmaker(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)
