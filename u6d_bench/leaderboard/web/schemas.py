"""The API's request and response models (pydantic), as the OpenAPI document shows them."""

# no `from __future__ import annotations`: FastAPI reads these annotations at run time

from typing import Any

from pydantic import BaseModel, Field


class SplitOut(BaseModel):
    name: str
    bundle_sha256: str = Field(description="sha256 of the bundle the split is scored against")
    n_submissions: int = Field(description="public scored submissions")
    info: dict[str, Any] = Field(description="source, counts and object names (no GT)")
    url: str


class Headline(BaseModel):
    iadd: float | None = Field(None, description="IADD AUC, pooled, percent")
    add: float | None = Field(None, description="ADD AUC, pooled, percent")
    adds: float | None = Field(None, description="ADD-S AUC, pooled, percent")
    acpd: float | None = Field(None, description="ACPD AUC, pooled, percent")
    bop19: float | None = Field(None, description="BOP19 average recall, percent (where the "
                                "split runs BOP19 and the bundle has depth for AR_VSD)")
    bop24: float | None = Field(None, description="BOP24 mAP, percent (where the split runs "
                                "BOP24)")


class SubmissionOut(BaseModel):
    id: int
    split: str
    team: str
    method: str
    description: str
    link: str
    public: bool
    status: str = Field(description="queued, scoring, scored or failed")
    error: str = Field(description="why scoring failed (empty otherwise)")
    sha256: str = Field(description="sha256 of the CSV (after gunzip)")
    filename: str
    size_bytes: int
    n_rows: int
    created_at: float
    scored_at: float | None
    scores: Headline
    warnings: list[dict[str, Any]]
    queue_position: int | None = None
    rank: int | None = Field(None, description="public rank on the split (by IADD AUC)")
    own: bool = Field(description="the caller's team owns it")
    duplicate: bool = Field(False, description="this exact file was already submitted")
    old_bundle: bool = Field(False, description="scored against a bundle the split has since "
                             "replaced (add-split --replace): not ranked")
    url: str


class LeaderboardEntry(BaseModel):
    rank: int | None = Field(description="public rank; None for the caller's private entries")
    id: int
    team: str
    method: str
    description: str
    link: str
    public: bool
    scores: Headline
    created_at: float
    url: str
    ci: list[float] | None = Field(
        default=None, description="95 % bootstrap interval (images resampled) of the sorted "
        "metric's pooled AUC, %; rounded to 0.01 where the split's GT is hidden")
    tie: bool = Field(default=False, description="not significantly different (paired "
                      "bootstrap, 95 %) from the ranked entry above")


class LeaderboardOut(BaseModel):
    split: str
    sort: str
    order: str
    page: int = Field(1, description="this page (1-based)")
    pages: int = Field(1, description="pages of per_page entries")
    total: int = Field(0, description="entries on all pages")
    entries: list[LeaderboardEntry]


class CompareOut(BaseModel):
    a: SubmissionOut
    b: SubmissionOut
    metrics: dict[str, dict[str, float | None]] = Field(
        description="metric -> {a, b, diff} pooled AUC percent"
    )
    per_object: list[dict[str, Any]]


class Problem(BaseModel):
    line: int | None = None
    column: str | None = None
    value: str | None = None
    message: str | None = None
    fix: str | None = None
    severity: str | None = None


class RejectedOut(BaseModel):
    detail: str
    errors: list[Problem] = []
    warnings: list[Problem] = []
    report: str = ""


class PatchIn(BaseModel):
    public: bool | None = None
    method: str | None = Field(None, min_length=1, max_length=200)
    description: str | None = Field(None, max_length=5000)


class MeOut(BaseModel):
    team: str
    token_prefix: str
    submissions: list[SubmissionOut]


class StatusOut(BaseModel):
    version: str
    database: str
    submissions: dict[str, int]
