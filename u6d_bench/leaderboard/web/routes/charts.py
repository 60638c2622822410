"""The charts of submissions (SVG or PNG, drawn by matplotlib, cached per scoring)."""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

import logging
import threading
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import Response

from u6d_bench.leaderboard import charts, egress
from u6d_bench.leaderboard.web.deps import (
    DB,
    MAX_ID,
    IdParam,
    Viewer,
    WebViewer,
    visible_or_404,
)
from u6d_bench.leaderboard.web.views import chart, curves_of, scores_of

#: worst-case overlays per submission (``/submissions/{id}/worst/{k}.png``, k < this)
N_WORST = 4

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


@router.get("/submissions/{sub_id}/worst/{k}.png", tags=["charts"], response_class=Response,
            responses={200: {"content": {"image/png": {}}}})
def worst(sub_id: IdParam, k: Annotated[int, PathParam(ge=0, le=N_WORST - 1)],
          request: Request, session: DB, viewer: WebViewer, api: Viewer):
    """The k-th worst matched instance by IADD (0 = worst), cropped, with the estimate
    only (no GT outline); 404 where the split's images are not public or its GT hidden."""
    team = (viewer or api).team_id if (viewer or api) else None
    s = visible_or_404(session, sub_id, team)
    settings = request.app.state.settings
    if not overlays_shown(settings, s):
        raise HTTPException(404, f"no overlays for submission {sub_id}")
    root = settings.images_root(s.split.name)
    key = ("worst", s.id, s.scored_at, s.split.bundle_sha256, str(root), int(k))
    cached = (settings.data_dir / "overlays"
              / f"{s.id}-{s.split.bundle_sha256[:16]}-{s.scored_at!r}-{int(k)}.png")
    return chart(request, key, "png", lambda: _worst_png(settings, s, int(k), root, cached))


#: one overlay rendering at a time per process (each evaluates the whole submission)
_RENDER_LOCK = threading.Lock()


def _worst_png(settings, s, k: int, root, cached) -> bytes:
    """The PNG from the disk cache, else all ``N_WORST`` drawn at once from the stored
    results (one evaluation) and cached on disk; 404 where fewer instances matched."""
    import io
    import os

    from PIL import Image

    from u6d_bench.errors import U6DError
    from u6d_bench.evaluation.vis.worst import worst_estimate_crops
    from u6d_bench.leaderboard import scoring
    from u6d_bench.leaderboard.storage.blobs import BlobStore
    from u6d_bench.results import read_results

    def path(j):
        return cached.with_name(f"{cached.name.rsplit('-', 1)[0]}-{j}.png")

    done = cached.with_name(cached.name.rsplit("-", 1)[0] + ".done")
    with _RENDER_LOCK:
        if not done.exists():
            bundle = scoring.load_bundle(settings.bundle_dir / f"{s.split.bundle_sha256}.u6d")
            try:
                table = read_results(BlobStore(settings.blob_dir).path(s.sha256), bundle=bundle)
                pics = worst_estimate_crops(bundle, table, N_WORST, root)
            except U6DError as e:  # images or meshes missing under the configured root
                logging.getLogger(__name__).warning("overlays of submission %s: %s", s.id, e)
                raise HTTPException(404, "no overlay: the images are not available") from None
            cached.parent.mkdir(mode=0o700, exist_ok=True)
            for j, pic in enumerate(pics):
                buf = io.BytesIO()
                Image.fromarray(pic).save(buf, format="PNG", optimize=True)
                tmp = path(j).with_name(f"{path(j).name}.{os.getpid()}.tmp")
                tmp.write_bytes(buf.getvalue())
                tmp.replace(path(j))
            done.touch()
    try:
        return path(k).read_bytes()
    except FileNotFoundError:
        raise HTTPException(404, f"fewer than {k + 1} matched instances") from None
