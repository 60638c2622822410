"""The charts of submissions (SVG or PNG, drawn by matplotlib, cached per scoring)."""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import Response

from u6d_bench.leaderboard import charts
from u6d_bench.leaderboard.web.deps import (
    DB,
    MAX_ID,
    IdParam,
    Viewer,
    WebViewer,
    visible_or_404,
)
from u6d_bench.leaderboard.web.views import chart, curves_of, scores_of

router = APIRouter()


@router.get("/submissions/{sub_id}/curves.{fmt}", tags=["charts"],
            response_class=Response, responses={200: {"content": {"image/svg+xml": {}}}})
def curves(sub_id: IdParam, fmt: Annotated[str, PathParam(pattern="^(svg|png)$")],
           request: Request, session: DB, viewer: WebViewer, api: Viewer):
    """Accuracy-vs-threshold curves of a scored submission."""
    team = (viewer or api).team_id if (viewer or api) else None
    s = visible_or_404(session, sub_id, team)
    scores = scores_of(s)
    return chart(request, ("curves", s.id, s.scored_at, s.method, fmt), fmt,
                 lambda: charts.curves_chart([(s.method, scores, curves_of(s))], fmt=fmt))


@router.get("/submissions/{sub_id}/per_object.{fmt}", tags=["charts"],
            response_class=Response, responses={200: {"content": {"image/svg+xml": {}}}})
def per_object(sub_id: IdParam, fmt: Annotated[str, PathParam(pattern="^(svg|png)$")],
               request: Request, session: DB, viewer: WebViewer, api: Viewer,
               metric: Annotated[str, Query(pattern="^(iadd|add|adds|acpd)$")] = "iadd"):
    """AUC per object of one metric (bars)."""
    team = (viewer or api).team_id if (viewer or api) else None
    s = visible_or_404(session, sub_id, team)
    scores = scores_of(s)
    return chart(request, ("per_object", s.id, s.scored_at, s.method, metric, fmt), fmt,
                 lambda: charts.per_object_chart([(s.method, scores)], metric, fmt=fmt))


@router.get("/submissions/{sub_id}/visibility.{fmt}", tags=["charts"],
            response_class=Response, responses={200: {"content": {"image/svg+xml": {}}}})
def visibility(sub_id: IdParam, fmt: Annotated[str, PathParam(pattern="^(svg|png)$")],
               request: Request, session: DB, viewer: WebViewer, api: Viewer):
    """Accuracy against visible fraction and distance to the camera."""
    team = (viewer or api).team_id if (viewer or api) else None
    s = visible_or_404(session, sub_id, team)
    scores = scores_of(s)
    return chart(request, ("visibility", s.id, s.scored_at, fmt), fmt,
                 lambda: charts.visibility_chart(scores, fmt=fmt))


@router.get("/compare/curves.{fmt}", tags=["charts"], response_class=Response,
            responses={200: {"content": {"image/svg+xml": {}}}})
def compare_curves(fmt: Annotated[str, PathParam(pattern="^(svg|png)$")], session: DB,
                   request: Request, viewer: WebViewer, api: Viewer,
                   a: Annotated[int, Query(ge=1, le=MAX_ID)],
                   b: Annotated[int, Query(ge=1, le=MAX_ID)]):
    """The curves of two submissions overlaid."""
    team = (viewer or api).team_id if (viewer or api) else None
    sa, sb = visible_or_404(session, a, team), visible_or_404(session, b, team)
    series = [(f"#{sa.id} {sa.method}", scores_of(sa), curves_of(sa)),
              (f"#{sb.id} {sb.method}", scores_of(sb), curves_of(sb))]
    key = ("compare", sa.id, sa.scored_at, sa.method, sb.id, sb.scored_at, sb.method, fmt)
    return chart(request, key, fmt, lambda: charts.curves_chart(series, fmt=fmt))
