"""The submissions API: upload, list, read, scores, edit, delete, compare; the status."""

# no `from __future__ import annotations`: FastAPI resolves the Annotated aliases

from typing import Annotated, Any

from fastapi import APIRouter, File, Form, HTTPException, Query, Request, UploadFile
from fastapi.responses import JSONResponse, Response

from u6d_bench import __version__
from u6d_bench.leaderboard import board, service
from u6d_bench.leaderboard.storage import repository as repo
from u6d_bench.leaderboard.web.deps import (
    DB,
    MAX_ID,
    IdParam,
    Token,
    Viewer,
    WebViewer,
    own_or_404,
    visible_or_404,
)
from u6d_bench.leaderboard.web.schemas import (
    CompareOut,
    PatchIn,
    RejectedOut,
    StatusOut,
    SubmissionOut,
)
from u6d_bench.leaderboard.web.text import clean_text
from u6d_bench.leaderboard.web.views import accept, compare_data, scores_of, sub_out

router = APIRouter()


@router.post(
    "/api/v1/submissions", response_model=SubmissionOut, status_code=202,
    tags=["submissions"],
    responses={200: {"model": SubmissionOut, "description": "the same file was already "
                     "submitted by this team for this split: that submission"},
               413: {"description": "file over the size limit"},
               422: {"model": RejectedOut, "description": "the file is invalid"}},
)
def api_submit(
    request: Request, session: DB, rec: Token,
    file: Annotated[UploadFile, File(description="result CSV (BOP19) or .csv.gz")],
    split: Annotated[str, Form(min_length=1, max_length=100)],
    method: Annotated[str, Form(min_length=1, max_length=200)],
    description: Annotated[str, Form(max_length=5000)] = "",
    link: Annotated[str, Form(max_length=500)] = "",
    public: Annotated[bool, Form()] = True,
    authors: Annotated[str, Form(max_length=500)] = "",
    publication: Annotated[str, Form(max_length=500)] = "",
    modality: Annotated[str, Form(max_length=10)] = "",
    training_data: Annotated[str, Form(max_length=10)] = "",
    detections: Annotated[str, Form(max_length=500)] = "",
    hardware: Annotated[str, Form(max_length=200)] = "",
):
    """Upload a result file. It is validated at once (an invalid file is rejected with
    its line-numbered errors), stored by its sha256, and queued for scoring. The method's
    metadata (authors, publication, modality rgb/depth/rgbd, training_data
    synthetic/real/both, detections, hardware) is optional."""
    meta = {"authors": authors, "publication": publication, "modality": modality,
            "training_data": training_data, "detections": detections, "hardware": hardware}
    sub, created = accept(request, session, rec.team_id, split, file, method=method,
                          description=description, link=link, public=public, meta=meta)
    out = sub_out(request, session, sub, rec.team_id, duplicate=not created)
    return JSONResponse(out.model_dump(), status_code=202 if created else 200)


@router.get("/api/v1/submissions", response_model=list[SubmissionOut], tags=["submissions"])
def api_my_submissions(request: Request, session: DB, rec: Token) -> list[SubmissionOut]:
    """The caller's team's submissions, newest first, with their status."""
    return [sub_out(request, session, s, rec.team_id)
            for s in repo.team_submissions(session, rec.team_id)]


@router.get("/api/v1/submissions/{sub_id}", response_model=SubmissionOut, tags=["submissions"])
def api_submission(request: Request, sub_id: IdParam, session: DB,
                   viewer: Viewer) -> SubmissionOut:
    team = viewer.team_id if viewer else None
    s = visible_or_404(session, sub_id, team)
    rank = board.rank_of(session, s)[0]
    return sub_out(request, session, s, team, rank=rank)


@router.get("/api/v1/submissions/{sub_id}/scores", response_model=dict[str, Any],
            tags=["submissions"])
def api_scores(sub_id: IdParam, session: DB, viewer: Viewer, web: WebViewer) -> dict:
    """The full scores (the ``scores.json`` that ``u6d-eval`` writes)."""
    viewer = viewer or web  # the submission page's download link, logged in on the web
    s = visible_or_404(session, sub_id, viewer.team_id if viewer else None)
    return scores_of(s)  # coarsened where the GT is hidden (egress)


@router.patch("/api/v1/submissions/{sub_id}", response_model=SubmissionOut,
              tags=["submissions"])
def api_patch(request: Request, sub_id: IdParam, body: PatchIn, session: DB,
              rec: Token) -> SubmissionOut:
    """Make a submission public or private, or edit its method name / description."""
    s = own_or_404(session, sub_id, rec.team_id)
    if body.public is not None:
        s.public = body.public
    if body.method is not None:
        m = clean_text(body.method, 200)
        if not m:
            raise HTTPException(422, "the method name cannot be empty or made only of "
                                "invisible characters")
        s.method = m
    if body.description is not None:
        s.description = clean_text(body.description, 5000, one_line=False)
    if body.public is not None or body.method is not None:  # the ranking changes with them
        board.recompute_session(session, s.split_id)
    session.commit()
    return sub_out(request, session, s, rec.team_id)


@router.delete("/api/v1/submissions/{sub_id}", status_code=204, tags=["submissions"])
def api_delete(request: Request, sub_id: IdParam, session: DB, rec: Token) -> Response:
    """Delete one of the caller's submissions (and its stored file)."""
    s = own_or_404(session, sub_id, rec.team_id)
    sid, sha = s.id, s.sha256
    session.commit()  # end the read; the delete runs in its own transaction
    st = request.app.state
    service.delete_submission(st.sessionmaker, st.blobs, sid, sha,
                              overlay_dir=st.settings.data_dir / "overlays")
    return Response(status_code=204)


@router.get("/api/v1/compare", response_model=CompareOut, tags=["submissions"])
def api_compare(
    request: Request, session: DB, viewer: Viewer,
    a: Annotated[int, Query(ge=1, le=MAX_ID)], b: Annotated[int, Query(ge=1, le=MAX_ID)],
) -> CompareOut:
    """Two submissions side by side: headline AUCs and per-object IADD AUCs."""
    team = viewer.team_id if viewer else None
    sa, sb = visible_or_404(session, a, team), visible_or_404(session, b, team)
    ca, cb = compare_data(sa, sb)
    return CompareOut(a=sub_out(request, session, sa, team),
                      b=sub_out(request, session, sb, team), metrics=ca, per_object=cb)


@router.get("/api/v1/status", response_model=StatusOut, tags=["service"])
def api_status(request: Request, session: DB) -> StatusOut:
    """Service health: version, database kind, submissions per status."""
    return StatusOut(version=__version__, database=request.app.state.engine.dialect.name,
                     submissions=repo.count_by_status(session))
