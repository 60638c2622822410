"""The charts of submissions (SVG or PNG, drawn by matplotlib, cached per scoring)."""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

import asyncio
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import Response

from u6d_bench.leaderboard import charts, egress, overlays
from u6d_bench.leaderboard.overlays import N_WORST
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
    if not egress.curves_shown(s.split):
        raise HTTPException(404, egress.NOT_DRAWN)
    return chart(request, ("curves", s.id, s.scored_at, s.method, fmt), fmt,
                 lambda: charts.curves_chart([(s.method, scores, curves_of(s))], fmt=fmt))


@router.get("/submissions/{sub_id}/per_object.{fmt}", tags=["charts"],
            response_class=Response, responses={200: {"content": {"image/svg+xml": {}}}})
def per_object(sub_id: IdParam, fmt: Annotated[str, PathParam(pattern="^(svg|png)$")],
               request: Request, session: DB, viewer: WebViewer, api: Viewer,
               metric: Annotated[str, Query(pattern="^(iadd|add|adds|acpd)$")] = "iadd"):
    """AUC per object of one metric (bars), drawn from the AUCs the split may show
    (rounded where its GT is hidden: the coordinates carry nothing finer)."""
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
    if not egress.analysis_shown(s.split):
        raise HTTPException(404, egress.NOT_DRAWN)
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
    if not (egress.curves_shown(sa.split) and egress.curves_shown(sb.split)):
        raise HTTPException(404, egress.NOT_DRAWN)
    series = [(f"#{sa.id} {sa.method}", scores_of(sa), curves_of(sa)),
              (f"#{sb.id} {sb.method}", scores_of(sb), curves_of(sb))]
    key = ("compare", sa.id, sa.scored_at, sa.method, sb.id, sb.scored_at, sb.method, fmt)
    return chart(request, key, fmt, lambda: charts.curves_chart(series, fmt=fmt))


def overlays_shown(settings, s) -> bool:
    """Whether submission ``s`` gets worst-case overlays: scored, on a split whose images
    the server was told are public, and whose GT is public (ranking instances by their
    error on a hidden-GT split would leak the GT, estimates only or not)."""
    return (s.status == "scored" and not s.split.gt_hidden
            and settings.images_root(s.split.name) is not None)


def _overlay_job(state, sub_id: int, team: int | None) -> overlays.OverlayJob:
    """What the render needs, read in a short session of its own (given back at once)."""
    with state.sessionmaker() as session:
        s = visible_or_404(session, sub_id, team)
        if not overlays_shown(state.settings, s):
            raise HTTPException(404, f"no overlays for submission {sub_id}")
        return overlays.OverlayJob(s.id, s.sha256, s.split.bundle_sha256, float(s.scored_at),
                                   state.settings.images_root(s.split.name))


@router.get("/submissions/{sub_id}/worst/{k}.png", tags=["charts"], response_class=Response,
            responses={200: {"content": {"image/png": {}}}})
async def worst(sub_id: IdParam, k: Annotated[int, PathParam(ge=0, le=N_WORST - 1)],
                request: Request, viewer: WebViewer, api: Viewer):
    """The k-th worst matched instance by IADD (0 = worst), cropped, with the estimate
    only (no GT outline); 404 where the split's images are not public or its GT hidden.
    Drawn by the app's bounded overlay executor (:mod:`u6d_bench.leaderboard.overlays`),
    never while a database connection is held; 503 with ``Retry-After`` while it is busy."""
    import anyio

    team = (viewer or api).team_id if (viewer or api) else None
    st = request.app.state
    job = await anyio.to_thread.run_sync(_overlay_job, st, sub_id, team)
    renderer = st.overlays
    try:
        data = renderer.cached(job, int(k))
        if data is None:
            # awaited, not blocking a thread: waiting requests cost no thread and no
            # connection; asyncio.wait does not cancel the render, which others share
            fut = asyncio.wrap_future(renderer.submit(job))
            done, _ = await asyncio.wait([fut], timeout=renderer.wait_s)
            if not done:
                raise overlays.Busy(max(1, int(renderer.wait_s)))
            fut.result()
            data = renderer.cached(job, int(k))
            if data is None:
                raise overlays.Unavailable("no overlay")
    except overlays.Busy as e:
        raise HTTPException(503, str(e), headers={"Retry-After": str(e.retry_after_s)}) \
            from None
    except overlays.Unavailable as e:
        raise HTTPException(404, str(e)) from None
    return Response(data, media_type="image/png",
                    headers={"cache-control": "private, max-age=60"})
