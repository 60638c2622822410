"""The splits API: the list, one split, its ranking."""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

import json
from typing import Annotated

from fastapi import APIRouter, Query, Request

from u6d_bench.leaderboard import board, ranking
from u6d_bench.leaderboard.storage import repository as repo
from u6d_bench.leaderboard.web.deps import DB, SplitParam, Viewer, split_or_404
from u6d_bench.leaderboard.web.schemas import LeaderboardEntry, LeaderboardOut, SplitOut
from u6d_bench.leaderboard.web.views import base_url, headline_of, marks_of

router = APIRouter()


@router.get("/api/v1/splits", response_model=list[SplitOut], tags=["splits"])
def api_splits(request: Request, session: DB) -> list[SplitOut]:
    """Every split that accepts submissions."""
    return [
        SplitOut(name=s.name, bundle_sha256=s.bundle_sha256, n_submissions=n,
                 info=json.loads(s.info_json), url=f"{base_url(request)}/splits/{s.name}")
        for s, n in repo.list_splits(session)
    ]


@router.get("/api/v1/splits/{split}", response_model=SplitOut, tags=["splits"])
def api_split(request: Request, split: SplitParam, session: DB) -> SplitOut:
    s = split_or_404(session, split)
    n = dict((x.name, c) for x, c in repo.list_splits(session)).get(s.name, 0)
    return SplitOut(name=s.name, bundle_sha256=s.bundle_sha256, n_submissions=n,
                    info=json.loads(s.info_json), url=f"{base_url(request)}/splits/{s.name}")


@router.get("/api/v1/splits/{split}/leaderboard", response_model=LeaderboardOut,
            tags=["splits"])
def api_leaderboard(
    request: Request, split: SplitParam, session: DB, viewer: Viewer,
    sort: Annotated[str | None, Query(pattern=ranking.SORT_PATTERN)] = None,
    order: Annotated[str, Query(pattern="^(asc|desc)$")] = "desc",
    all_: Annotated[int, Query(alias="all", ge=0, le=1)] = 0,
    page: Annotated[int, Query(ge=1, le=100000)] = 1,
    per_page: Annotated[int, Query(ge=1, le=board.MAX_PER_PAGE)] = board.MAX_PER_PAGE,
    team: Annotated[str | None, Query(max_length=200)] = None,
) -> LeaderboardOut:
    """The ranking (by the split's rank_by metric unless ``sort`` says otherwise; the rank
    numbers follow a metric sort); each (team, method) once, its best public submission,
    unless ``all=1``; with a token, the team's private entries are included (rank null).
    ``page``/``per_page`` (at most 1000) page through it; ``team`` keeps one team's rows;
    ranks and ties are those of the whole split."""
    s = split_or_404(session, split)
    sort = ranking.default_sort(s, sort)
    pg = board.board(session, s, viewer.team_id if viewer else None, sort, order,
                     per_method=not all_, team=team, page=page, per_page=per_page)
    marks = marks_of(pg["rows"])
    return LeaderboardOut(split=s.name, sort=sort, order=order, page=pg["page"],
                          pages=pg["pages"], total=pg["total"], entries=[
        LeaderboardEntry(
            rank=e.rank, id=x.id, team=x.team.name, method=x.method,
            description=x.description, link=x.link, public=x.public,
            created_at=x.created_at, scores=headline_of(x),
            url=f"{base_url(request)}/submissions/{x.id}", **ranking.api_marks(marks, x.id),
        ) for e in pg["rows"] for x in (e.sub,)
    ])
