"""The database schema (SQLAlchemy 2 declarative models).

Times are float seconds since the epoch (UTC): portable across SQLite and PostgreSQL
and trivially comparable for job leases. The Alembic migrations in
``u6d_bench/leaderboard/migrations/versions`` create exactly these tables; a test checks
that the two agree.
"""

from __future__ import annotations

from sqlalchemy import (
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    true,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

#: submission / job states, in the order a submission goes through them
STATUSES = ("queued", "scoring", "scored", "failed")


class Base(DeclarativeBase):
    pass


class Team(Base):
    __tablename__ = "teams"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    created_at: Mapped[float] = mapped_column(Float)

    tokens: Mapped[list[ApiToken]] = relationship(back_populates="team")


class ApiToken(Base):
    """An API token; only its SHA-256 is stored (tokens are 256-bit random strings)."""

    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    team_id: Mapped[int] = mapped_column(ForeignKey("teams.id", ondelete="CASCADE"), index=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    prefix: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[float] = mapped_column(Float)
    revoked: Mapped[bool] = mapped_column(Boolean, default=False)

    team: Mapped[Team] = relationship(back_populates="tokens")


class Split(Base):
    """A registered bundle; the file lives at ``bundles/<bundle_sha256>.u6d`` on the server."""

    __tablename__ = "splits"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    bundle_sha256: Mapped[str] = mapped_column(String(64))
    #: public description: source, package version, counts (no GT)
    info_json: Mapped[str] = mapped_column(Text, default="{}")
    created_at: Mapped[float] = mapped_column(Float)
    #: the GT stays on the server: scores are coarsened and submissions are rationed
    #: (migration 0003)
    gt_hidden: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())
    #: scored submissions per team per 24 h; None: the deployment's default
    quota_per_day: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: the metric that ranks the split: iadd, add, adds, acpd, bop19, bop24 (migration 0005)
    rank_by: Mapped[str] = mapped_column(String(20), default="iadd", server_default="iadd")
    #: when its stored ranking (``rankings``) was last computed; None: never (migration 0007)
    ranked_at: Mapped[float | None] = mapped_column(Float, nullable=True)


class Blob(Base):
    """One stored file; its row is the lock that orders uploads and deletes of the same
    bytes (migration 0003). The file's references are the submissions with its sha256."""

    __tablename__ = "blobs"

    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    touched_at: Mapped[float] = mapped_column(Float)


class WebSession(Base):
    """A logged-in browser: the cookie names this row (signed); logout deletes it."""

    __tablename__ = "web_sessions"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    token_id: Mapped[int] = mapped_column(ForeignKey("api_tokens.id", ondelete="CASCADE"),
                                          index=True)
    created_at: Mapped[float] = mapped_column(Float)


class QuotaLog(Base):
    """One line per accepted submission, kept when the submission is deleted (so that a
    delete does not give a probe back)."""

    __tablename__ = "quota_log"
    __table_args__ = (Index("ix_quota_log_team_split", "team_id", "split_id", "created_at"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    team_id: Mapped[int] = mapped_column(ForeignKey("teams.id", ondelete="CASCADE"))
    split_id: Mapped[int] = mapped_column(ForeignKey("splits.id", ondelete="CASCADE"))
    created_at: Mapped[float] = mapped_column(Float)


class Submission(Base):
    __tablename__ = "submissions"
    __table_args__ = (
        # the same file from the same team for the same split is one submission
        UniqueConstraint("team_id", "split_id", "sha256", name="uq_submission_content"),
        Index("ix_submissions_board", "split_id", "status", "public"),
        Index("ix_submissions_rows", "team_id", "split_id", "rows_sha256"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    team_id: Mapped[int] = mapped_column(ForeignKey("teams.id", ondelete="CASCADE"), index=True)
    split_id: Mapped[int] = mapped_column(ForeignKey("splits.id", ondelete="CASCADE"))
    method: Mapped[str] = mapped_column(String(200))
    description: Mapped[str] = mapped_column(Text, default="")
    link: Mapped[str] = mapped_column(String(500), default="")
    #: optional method metadata (web.text.META: authors, publication, modality...), JSON
    meta_json: Mapped[str] = mapped_column(Text, default="{}", server_default="{}")
    public: Mapped[bool] = mapped_column(Boolean, default=True)
    #: SHA-256 of the CSV (after gunzip); the file is ``submissions/sha256/<2>/<sha>.csv``
    sha256: Mapped[str] = mapped_column(String(64), index=True)
    #: SHA-256 of the parsed rows: byte variants of the same results are one submission
    #: (migration 0003)
    rows_sha256: Mapped[str] = mapped_column(String(64), default="", server_default="")
    filename: Mapped[str] = mapped_column(String(255), default="")
    size_bytes: Mapped[int] = mapped_column(BigInteger, default=0)
    n_rows: Mapped[int] = mapped_column(BigInteger, default=0)
    status: Mapped[str] = mapped_column(String(16), default="queued")
    error: Mapped[str] = mapped_column(Text, default="")
    warnings_json: Mapped[str] = mapped_column(Text, default="[]")
    scores_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    #: pooled accuracy curves per metric (sampled), for the charts (migration 0002)
    curves_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    #: resampled headline AUCs (leaderboard.ranking.pack_replicates); never served
    replicates_json: Mapped[str | None] = mapped_column(Text, nullable=True)
    bundle_sha256: Mapped[str] = mapped_column(String(64), default="")
    # headline numbers (pooled AUC, %) copied out of scores_json so that ranking is SQL
    iadd_auc: Mapped[float | None] = mapped_column(Float, nullable=True)
    add_auc: Mapped[float | None] = mapped_column(Float, nullable=True)
    adds_auc: Mapped[float | None] = mapped_column(Float, nullable=True)
    acpd_auc: Mapped[float | None] = mapped_column(Float, nullable=True)
    #: BOP19 average recall and BOP24 mAP, percent, where the split asks for them (0005)
    bop19_ar: Mapped[float | None] = mapped_column(Float, nullable=True)
    bop24_ap: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    scored_at: Mapped[float | None] = mapped_column(Float, nullable=True)

    team: Mapped[Team] = relationship()
    split: Mapped[Split] = relationship()


class Job(Base):
    """One scoring job per submission, claimed by one worker at a time under a lease."""

    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_claim", "status", "heartbeat_at"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    submission_id: Mapped[int] = mapped_column(
        ForeignKey("submissions.id", ondelete="CASCADE"), unique=True
    )
    status: Mapped[str] = mapped_column(String(16), default="queued")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    #: random per claim: a worker that lost its lease cannot write results any more
    claim_token: Mapped[str] = mapped_column(String(64), default="")
    worker: Mapped[str] = mapped_column(String(200), default="")
    claimed_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    heartbeat_at: Mapped[float | None] = mapped_column(Float, nullable=True)
    created_at: Mapped[float] = mapped_column(Float)
    finished_at: Mapped[float | None] = mapped_column(Float, nullable=True)


class Ranking(Base):
    """One scored submission's place in one sort of its split's ranking, computed once per
    change of the split's scored submissions (:func:`u6d_bench.leaderboard.board.recompute`),
    never at page time (migration 0007). Every scored submission against the split's
    current bundle has a row per sort, private ones too (unranked, placed by value, for
    their team's own view); the figures are those :mod:`u6d_bench.leaderboard.egress`
    lets the split show."""

    __tablename__ = "rankings"
    __table_args__ = (Index("ix_rankings_order", "split_id", "sort", "position"),)

    split_id: Mapped[int] = mapped_column(ForeignKey("splits.id", ondelete="CASCADE"),
                                          primary_key=True)
    #: a metric (iadd, add, adds, acpd, bop19, bop24) or a mean per object (iadd_mean, ...)
    sort: Mapped[str] = mapped_column(String(40), primary_key=True)
    submission_id: Mapped[int] = mapped_column(
        ForeignKey("submissions.id", ondelete="CASCADE"), primary_key=True, index=True)
    #: 1-based place of the whole split, best first, missing values last
    position: Mapped[int] = mapped_column(Integer)
    has_value: Mapped[bool] = mapped_column(Boolean)
    #: the sorted figure as shown (rounded on a hidden split)
    value: Mapped[float | None] = mapped_column(Float, nullable=True)
    #: rank among all public submissions / among each (team, method)'s best; None: not
    rank_all: Mapped[int | None] = mapped_column(Integer, nullable=True)
    rank_method: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: not significantly different from the ranked row above (paired bootstrap, 95 %)
    tie_all: Mapped[bool] = mapped_column(Boolean, default=False)
    tie_method: Mapped[bool] = mapped_column(Boolean, default=False)
    #: the sorted metric's 95 % interval and mean per object (percent, as shown)
    ci_low: Mapped[float | None] = mapped_column(Float, nullable=True)
    ci_high: Mapped[float | None] = mapped_column(Float, nullable=True)
    mean: Mapped[float | None] = mapped_column(Float, nullable=True)
    #: the file's mean runtime per image, s
    time_s: Mapped[float | None] = mapped_column(Float, nullable=True)
