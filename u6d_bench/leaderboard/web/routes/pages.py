"""The HTML pages (rendered on the server, no JavaScript) and their forms; /healthz."""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

import csv
import io
import json
import time
from typing import Annotated

from fastapi import APIRouter, File, Form, Query, Request, UploadFile
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from u6d_bench.leaderboard import board, egress, ranking, scoring, security, service
from u6d_bench.leaderboard.storage import repository as repo
from u6d_bench.leaderboard.web.deps import (
    DB,
    MAX_ID,
    IdParam,
    SplitParam,
    WebViewer,
    check_csrf,
    own_or_404,
    split_or_404,
    visible_or_404,
    web_login_required,
)
from u6d_bench.leaderboard.web.routes.charts import N_WORST, overlays_shown
from u6d_bench.leaderboard.web.text import META, Rejected, _fmt_time, meta_rows
from u6d_bench.leaderboard.web.views import (
    accept,
    compare_data,
    marks_of,
    page,
    quotas_of,
)

#: Metrics the per-object chart route draws (its ``metric`` query).
PER_OBJECT_CHARTS = ("iadd", "add", "adds", "acpd")

router = APIRouter()


@router.get("/", response_class=HTMLResponse, include_in_schema=False)
def index(request: Request, session: DB, viewer: WebViewer):
    return page(request, "index.html", {"splits": repo.list_splits(session)}, viewer=viewer)


@router.get("/splits/{split}", response_class=HTMLResponse, include_in_schema=False)
def split_page(request: Request, split: SplitParam, session: DB, viewer: WebViewer,
               sort: Annotated[str | None, Query(pattern=ranking.SORT_PATTERN)] = None,
               order: Annotated[str, Query(pattern="^(asc|desc)$")] = "desc",
               team: Annotated[str | None, Query(max_length=200)] = None,
               page_no: Annotated[int, Query(alias="page", ge=1, le=100000)] = 1,
               all_: Annotated[int, Query(alias="all", ge=0, le=1)] = 0):
    s = split_or_404(session, split)
    sort = ranking.default_sort(s, sort)
    # one page in one query; ranks, ties and marks are the stored ones of the whole split
    pg = board.board(session, s, viewer.team_id if viewer else None, sort, order,
                     per_method=not all_, team=team, page=page_no,
                     per_page=board.PER_PAGE)
    rows = [(e.rank, e.sub) for e in pg["rows"]]
    return page(request, "split.html", {
        "pg": pg, "split": s, "info": json.loads(s.info_json), "rows": rows,
        "sort": sort, "order": order,
        "columns": ranking.columns(s, board.bop_columns(session, s)),
        "marks": marks_of(pg["rows"]), "heads": {x.id: egress.headline(x) for _, x in rows},
        "ci_key": ranking.metric_of(ranking.rank_sort(s, sort)),
        "all": all_, "mean_sort": ranking.metric_of(sort) + "_mean"
        if ranking.metric_of(sort) in scoring.HEADLINE else "iadd_mean",
    }, viewer=viewer)


@router.get("/splits/{split}/leaderboard.csv", include_in_schema=False)
def split_csv(split: SplitParam, session: DB):
    s = split_or_404(session, split)
    buf = io.StringIO()
    w = csv.writer(buf, quoting=csv.QUOTE_ALL)  # and every cell defused
    w.writerow(["rank", "id", "team", "method", "iadd_auc", "add_auc", "adds_auc",
                "acpd_auc", "link", "submitted_utc"])
    pg = board.board(session, s, None, ranking.default_sort(s, None), "desc", per_page=None)
    for e in pg["rows"]:
        x, head = e.sub, egress.headline(e.sub)
        w.writerow([security.csv_cell(v) for v in (
            e.rank, x.id, x.team.name, x.method, head["iadd"], head["add"], head["adds"],
            head["acpd"], x.link, _fmt_time(x.created_at))])
    return Response(buf.getvalue(), media_type="text/csv; charset=utf-8", headers={
        "content-disposition": f'attachment; filename="leaderboard-{s.id}.csv"'})


@router.get("/submissions/{sub_id}", response_class=HTMLResponse, include_in_schema=False)
def submission_page(request: Request, sub_id: IdParam, session: DB, viewer: WebViewer,
                    chart: Annotated[str, Query(pattern="^(iadd|add|adds|acpd)$")] = "iadd"):
    """A submission's scores; ``chart`` picks the metric of the per-object chart."""
    team = viewer.team_id if viewer else None
    s = visible_or_404(session, sub_id, team)
    scores = egress.scores(s) if s.status == "scored" else {}
    keys = [k for k in scoring.HEADLINE if scoring.metric_entry(scores, k)]
    per = {}
    for k in keys:
        for r in scoring.per_object(scores, k):
            per.setdefault(r["obj_id"], {"name": r["name"]})[k] = r["auc"]
    rank, n_ranked, per_method = board.rank_of(session, s)
    others = []
    if s.status == "scored":
        near = board.board(session, s.split, team, ranking.default_sort(s.split, None),
                           per_method=False, per_page=51)
        others = [e.sub for e in near["rows"] if e.sub.id != s.id][:50]
    return page(request, "submission.html", {
        "s": s, "scores": scores, "keys": keys, "head": egress.headline(s),
        "labels": {k: scoring.HEADLINE[k][0] for k in scoring.HEADLINE},
        "means": {k: scoring.mean_per_object_auc(scoring.metric_entry(scores, k))
                  for k in keys},
        # of a headline metric without a submission column (registered at run time)
        "pooled": {k: scoring.pooled_auc(scoring.metric_entry(scores, k)) for k in keys},
        "per_object": sorted(per.items()), "rank": rank, "own": team == s.team_id,
        "n_ranked": n_ranked, "rank_per_method": per_method,
        "warnings": egress.warnings(s),
        "curves_shown": egress.curves_shown(s.split),
        "analysis_shown": egress.analysis_shown(s.split),
        "queue_position": repo.queued_position(session, s), "others": others,
        "meta": meta_rows(s.meta_json),
        # The per-object chart's metric switch (the AUC metrics the scores have).
        "chart_keys": [k for k in keys if k in PER_OBJECT_CHARTS],
        "chart": chart if chart in keys else next(
            (k for k in keys if k in PER_OBJECT_CHARTS), "iadd"),
        "worst_k": range(N_WORST) if overlays_shown(request.app.state.settings, s) else (),
    }, viewer=viewer)


@router.get("/compare", response_class=HTMLResponse, include_in_schema=False)
def compare_page(request: Request, session: DB, viewer: WebViewer,
                 a: Annotated[int, Query(ge=1, le=MAX_ID)],
                 b: Annotated[int, Query(ge=1, le=MAX_ID)]):
    team = viewer.team_id if viewer else None
    sa, sb = visible_or_404(session, a, team), visible_or_404(session, b, team)
    metrics, per = compare_data(sa, sb)
    return page(request, "compare.html", {
        "a": sa, "b": sb, "metrics": metrics, "per_object": per,
        "labels": {k: scoring.HEADLINE[k][0] for k in scoring.HEADLINE},
        "both_scored": sa.status == "scored" and sb.status == "scored",
        "curves_shown": egress.curves_shown(sa.split) and egress.curves_shown(sb.split),
    }, viewer=viewer)


@router.get("/me", response_class=HTMLResponse, include_in_schema=False)
def me_page(request: Request, session: DB, viewer: WebViewer):
    if viewer is None:
        return RedirectResponse("/login", status_code=303)
    subs = repo.team_submissions(session, viewer.team_id)
    pending = any(s.status in ("queued", "scoring") for s in subs)
    return page(request, "me.html", {"subs": subs, "pending": pending,
                                     "heads": {s.id: egress.headline(s) for s in subs}},
                viewer=viewer)


@router.get("/submit", response_class=HTMLResponse, include_in_schema=False)
def submit_page(request: Request, session: DB, viewer: WebViewer,
                split: Annotated[str, Query(max_length=100)] = ""):
    if viewer is None:
        return RedirectResponse("/login", status_code=303)
    settings = request.app.state.settings
    return page(request, "submit.html", {
        "splits": [s for s, _ in repo.list_splits(session)], "selected": split,
        "rejected": None, "form": {}, "meta_fields": META,
        "max_mb": settings.max_upload_bytes / 1e6,
        "quotas": quotas_of(request, session, viewer.team_id),
    }, viewer=viewer)


@router.post("/submit", include_in_schema=False)
def submit_form(
    request: Request, session: DB, viewer: WebViewer,
    file: Annotated[UploadFile, File()],
    split: Annotated[str, Form(max_length=100)] = "",
    method: Annotated[str, Form(max_length=200)] = "",
    description: Annotated[str, Form(max_length=5000)] = "",
    link: Annotated[str, Form(max_length=500)] = "",
    private: Annotated[str, Form(max_length=10)] = "",
    csrf: Annotated[str, Form(max_length=200)] = "",
    authors: Annotated[str, Form(max_length=500)] = "",
    publication: Annotated[str, Form(max_length=500)] = "",
    modality: Annotated[str, Form(max_length=10)] = "",
    training_data: Annotated[str, Form(max_length=10)] = "",
    detections: Annotated[str, Form(max_length=500)] = "",
    hardware: Annotated[str, Form(max_length=200)] = "",
):
    settings = request.app.state.settings
    check_csrf(request, csrf)
    rec = web_login_required(viewer)
    meta = {"authors": authors, "publication": publication, "modality": modality,
            "training_data": training_data, "detections": detections, "hardware": hardware}
    try:
        sub, _ = accept(request, session, rec.team_id, split, file, method=method,
                        description=description, link=link, public=not private, meta=meta)
    except Rejected as e:
        return page(request, "submit.html", {
            "splits": [s for s, _ in repo.list_splits(session)], "selected": split,
            "rejected": e, "max_mb": settings.max_upload_bytes / 1e6,
            "quotas": quotas_of(request, session, rec.team_id),
            "form": {"method": method, "description": description, "link": link,
                     "private": bool(private), **meta}, "meta_fields": META,
        }, viewer=viewer, status=422)
    return RedirectResponse(f"/submissions/{sub.id}", status_code=303)


@router.post("/submissions/{sub_id}/visibility", include_in_schema=False)
def visibility_form(request: Request, sub_id: IdParam, session: DB, viewer: WebViewer,
                    public: Annotated[str, Form(max_length=10)] = "",
                    csrf: Annotated[str, Form(max_length=200)] = ""):
    check_csrf(request, csrf)
    rec = web_login_required(viewer)
    s = own_or_404(session, sub_id, rec.team_id)
    s.public = public == "1"
    board.recompute_session(session, s.split_id)
    session.commit()
    return RedirectResponse(f"/submissions/{s.id}", status_code=303)


@router.post("/submissions/{sub_id}/delete", include_in_schema=False)
def delete_form(request: Request, sub_id: IdParam, session: DB, viewer: WebViewer,
                csrf: Annotated[str, Form(max_length=200)] = ""):
    check_csrf(request, csrf)
    rec = web_login_required(viewer)
    s = own_or_404(session, sub_id, rec.team_id)
    sid, sha = s.id, s.sha256
    session.commit()  # end the read; the delete runs in its own transaction
    st = request.app.state
    service.delete_submission(st.sessionmaker, st.blobs, sid, sha,
                              overlay_dir=st.settings.data_dir / "overlays")
    return RedirectResponse("/me", status_code=303)


@router.get("/healthz", include_in_schema=False)
def healthz():
    return {"ok": True, "time": time.time()}
