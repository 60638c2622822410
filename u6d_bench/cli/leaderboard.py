"""`u6d-leaderboard`: run the leaderboard web server and its scoring workers.

    u6d-leaderboard add-split novel.u6d            # register a bundle under its split
    u6d-leaderboard add-team "My Lab"              # prints the team's API token
    u6d-leaderboard serve --host 127.0.0.1 --port 8000
    u6d-leaderboard worker                         # one or more, anywhere the DB reaches

Every subcommand takes --data DIR (default $U6D_DATA/leaderboard or ~/.u6d/leaderboard)
and --db URL (default: a SQLite file in DIR; postgresql+psycopg://... for deployments).
"""

from __future__ import annotations

import importlib
import logging
import os
import signal
import threading
from pathlib import Path

import click

from u6d_bench.cli._common import friendly_errors, version_option
from u6d_bench.errors import U6DError

_EXTRA = "pip install 'u6d-bench[leaderboard]'"


def _need_stack():
    try:
        import alembic  # noqa: F401
        import fastapi  # noqa: F401
        import jinja2  # noqa: F401
        import sqlalchemy  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as e:
        raise U6DError(f"the leaderboard needs {e.name}", hint=_EXTRA) from None


def common(fn):
    fn = click.option("--db", "db_url", envvar="U6D_LEADERBOARD_DB", default=None,
                      metavar="URL",
                      help="SQLAlchemy URL (env U6D_LEADERBOARD_DB); default: SQLite in "
                      "--data.")(fn)
    fn = click.option("--data", "data_dir", envvar="U6D_LEADERBOARD_DATA", default=None,
                      type=click.Path(file_okay=False, path_type=Path), metavar="DIR",
                      help="Data directory: submissions, bundles, SQLite file, secret "
                           "(env U6D_LEADERBOARD_DATA; default $U6D_DATA/leaderboard).")(fn)
    return fn


def _settings(data_dir, db_url, **kw):
    _need_stack()
    from u6d_bench.leaderboard.config import make_settings

    return make_settings(data_dir, db_url, **kw)


def _engine(settings):
    from u6d_bench.leaderboard import migrate
    from u6d_bench.leaderboard.storage import make_engine

    engine = make_engine(settings.database_url)
    try:
        migrate.upgrade(engine, lock_dir=settings.data_dir)
    except Exception as e:  # connection refused, auth failure, ...
        if isinstance(e, U6DError):
            raise
        raise U6DError(f"cannot open the database: {type(e).__name__}: {e}".split("\n")[0],
                       hint="check --db (server running? user/password? database exists?)"
                       ) from None
    return engine


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@version_option("u6d-leaderboard")
def main():
    """The u6d-bench leaderboard: web server, scoring workers, administration."""


#: seconds uvicorn waits for requests in flight after SIGTERM before cancelling them
GRACEFUL_S = 10


@main.command()
@common
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port", default=8000, show_default=True, type=int)
@click.option("--max-upload-mb", default=200.0, show_default=True, type=float,
              help="Largest accepted upload.")
@click.option("--rate", "rate_per_minute", default=120, show_default=True, type=int,
              help="Requests a minute per token.")
@click.option("--quota-per-day", default=5, show_default=True, type=click.IntRange(min=0),
              help="Submissions per team per split per 24 h where the GT is hidden "
                   "(add-split --quota-per-day overrides it per split).")
@click.option("--public-url", default=None, help="URL users see (behind a reverse proxy).")
@click.option("--secure-cookies/--no-secure-cookies", default=False,
              help="Mark cookies Secure (use when served over HTTPS).")
@click.option("--workers", "web_workers", default=1, show_default=True, type=int,
              help="uvicorn worker processes.")
@click.option("--proxy-headers/--no-proxy-headers", default=True, show_default=True,
              help="Trust X-Forwarded-* from --forwarded-allow-ips.")
@click.option("--forwarded-allow-ips", default="127.0.0.1", show_default=True)
@click.option("--images", "images", multiple=True, metavar="SPLIT=ROOT",
              help="A split whose images are public, with the dataset folder its bundle was "
                   "built from: its submission pages show worst-case overlays (estimates "
                   "only; not on hidden-GT splits). Repeatable; adds to $U6D_LB_IMAGES.")
@click.option("--graceful-shutdown-s", "graceful_s", default=GRACEFUL_S, show_default=True,
              type=click.FloatRange(min=0.0),
              help="Seconds requests in flight may finish after SIGTERM before they are "
                   "cancelled (keep it under your orchestrator's stop timeout).")
@friendly_errors
def serve(data_dir, db_url, host, port, max_upload_mb, rate_per_minute, quota_per_day,
          public_url, secure_cookies, web_workers, proxy_headers, forwarded_allow_ips, images,
          graceful_s):
    """Run the web server (HTML pages and the JSON API; OpenAPI at /openapi.json)."""
    _need_stack()
    import uvicorn

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard.config import parse_images

    env_images = (os.environ.get("U6D_LB_IMAGES") or "").split(";")
    settings = _settings(data_dir, db_url, max_upload_bytes=int(max_upload_mb * 1e6),
                         images=parse_images([*env_images, *images]),
                         max_csv_bytes=int(5 * max_upload_mb * 1e6),
                         rate_per_minute=rate_per_minute, quota_per_day=quota_per_day,
                         public_url=public_url,
                         secure_cookies=secure_cookies)
    engine = _engine(settings)
    click.echo(f"u6d-leaderboard: data {settings.data_dir}, database {engine.dialect.name}; "
               f"http://{host}:{port}/", err=True)
    if web_workers > 1:
        # uvicorn's multi-process mode imports the app by name: pass settings via env
        os.environ["U6D_LEADERBOARD_DATA"] = str(settings.data_dir)
        if db_url:
            os.environ["U6D_LEADERBOARD_DB"] = db_url
        os.environ["U6D_LEADERBOARD_MAX_UPLOAD"] = str(settings.max_upload_bytes)
        os.environ["U6D_LEADERBOARD_RATE"] = str(rate_per_minute)
        os.environ["U6D_LEADERBOARD_QUOTA"] = str(quota_per_day)
        os.environ["U6D_LEADERBOARD_SECURE_COOKIES"] = "1" if secure_cookies else ""
        if public_url:
            os.environ["U6D_LEADERBOARD_PUBLIC_URL"] = public_url
        os.environ["U6D_LB_IMAGES"] = ";".join(f"{s}={r}" for s, r in settings.images)
        uvicorn.run("u6d_bench.leaderboard.app:app_from_env", factory=True, host=host,
                    port=port, workers=web_workers, proxy_headers=proxy_headers,
                    forwarded_allow_ips=forwarded_allow_ips, log_level="info",
                    timeout_graceful_shutdown=graceful_s)
        return
    app = app_module.create_app(settings, engine=engine, migrate_db=False)
    uvicorn.run(app, host=host, port=port, proxy_headers=proxy_headers,
                forwarded_allow_ips=forwarded_allow_ips, log_level="info",
                timeout_graceful_shutdown=graceful_s)
    _exit_now()


def _exit_now() -> None:
    """Leave at once once uvicorn has shut down: a request handler still running in a
    worker thread (validating a large upload) must not keep a stopped server alive. The
    database is transactional and uploads are written atomically, so nothing is lost."""
    import os
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


@main.command()
@common
@click.option("--once", is_flag=True, help="Exit when the queue is empty.")
@click.option("--max-jobs", type=int, default=None, help="Exit after this many jobs.")
@click.option("--poll", "poll_s", type=float, default=1.0, show_default=True,
              help="Seconds between queue polls when idle.")
@click.option("--lease", "lease_s", type=float, default=60.0, show_default=True,
              help="Seconds without a heartbeat after which a job counts as crashed.")
@click.option("--max-attempts", type=int, default=3, show_default=True)
@click.option("--scorer", default=None, metavar="MODULE:FUNC",
              help="Scoring function (results_path, bundle) -> dict; default "
                   "u6d_bench.evaluation:score_results.")
@click.option("-v", "--verbose", is_flag=True)
@friendly_errors
def worker(data_dir, db_url, once, max_jobs, poll_s, lease_s, max_attempts, scorer, verbose):
    """Score queued submissions (run as many as you like, on any machine that sees the
    database and the data directory)."""
    _need_stack()
    from u6d_bench.leaderboard.worker import run_worker, worker_name

    logging.basicConfig(level=logging.INFO if verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(message)s")
    settings = _settings(data_dir, db_url, lease_s=lease_s, max_attempts=max_attempts)
    engine = _engine(settings)
    fn = None
    if scorer:
        mod, _, attr = scorer.partition(":")
        try:
            fn = getattr(importlib.import_module(mod), attr or "score_results")
        except (ImportError, AttributeError) as e:
            raise U6DError(f"cannot load scorer {scorer!r}: {e}") from None
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    name = worker_name()
    click.echo(f"worker {name}: data {settings.data_dir}, database {engine.dialect.name}",
               err=True)
    n = run_worker(settings, engine, scorer=fn, once=once, max_jobs=max_jobs, poll_s=poll_s,
                   stop=stop, name=name,
                   on_status=lambda c, s: click.echo(f"submission {c.submission_id}: {s}",
                                                     err=True))
    click.echo(f"worker {name}: {n} job(s) processed", err=True)


@main.command("add-split")
@common
@click.argument("bundle", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--name", default=None, help="Split name (default: the bundle's own).")
@click.option("--replace", is_flag=True, help="Replace the bundle of an existing split.")
@click.option("--quota-per-day", type=click.IntRange(min=0), default=None,
              help="Submissions per team per 24 h on this split (default: 5).")
@click.option("--public-gt", is_flag=True,
              help="The split's GT is public: no quota, scores at full precision.")
@click.option("--rank-by", default=None,
              type=click.Choice(["iadd", "add", "adds", "acpd", "bop19", "bop24"]),
              help="The metric that ranks the split (default: iadd, or the split's current "
                   "one). bop19/bop24 also run that BOP protocol on every submission and "
                   "need a bundle with the raw BOP tables.")
@click.option("--task", default=None, type=click.Choice(["pose", "segm", "bbox"]),
              help="What the split takes (default: pose, or the split's current one): pose "
                   "result CSVs, or BOP COCO result JSON of the 2D stage (segm: masks, bbox: "
                   "boxes), scored as u6d-eval --coco and ranked by AP; needs a bundle with "
                   "the 2D ground truth.")
@friendly_errors
def add_split(data_dir, db_url, bundle, name, replace, quota_per_day, public_gt, rank_by,
              task):
    """Register a bundle (its GT stays on the server and is never served).

    Its GT counts as hidden (unless --public-gt): each team gets --quota-per-day scored
    submissions per 24 h and the scores API gives AUCs rounded to 0.01 and counts only.
    """
    _need_stack()
    from sqlalchemy import func, select

    from u6d_bench.leaderboard import coco_task, ranking, scoring
    from u6d_bench.leaderboard.storage import make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo
    from u6d_bench.leaderboard.storage.models import Submission

    if task in coco_task.TASKS:  # a 2D split is ranked by its task's AP, by nothing else
        if rank_by not in (None, task):
            raise U6DError(f"--task {task} is ranked by its AP, not --rank-by {rank_by}",
                           hint="leave out --rank-by")
        rank_by = task
    elif task == "pose" and coco_task.is_2d(rank_by):
        raise U6DError(f"--rank-by {rank_by} is a 2D task", hint=f"pass --task {rank_by}")
    if rank_by is not None:  # before anything is registered
        ranking.check_rank_by(rank_by, scoring.load_bundle(bundle))
    settings = _settings(data_dir, db_url)
    engine = _engine(settings)
    with make_sessionmaker(engine)() as session:
        split = repo.add_split(session, settings.bundle_dir, bundle, name=name, replace=replace)
        was_2d = coco_task.is_2d(split.rank_by)
        if task == "pose" and was_2d and rank_by is None:
            rank_by = "iadd"
        if rank_by is not None and coco_task.is_2d(rank_by) != was_2d and session.scalar(
                select(func.count()).select_from(Submission)
                .where(Submission.split_id == split.id)):
            raise U6DError(f"split {split.name!r} has submissions of its "
                           f"{'2D' if was_2d else 'pose'} task: its task cannot change",
                           hint="register the bundle as another split (--name)")
        if rank_by is not None:
            split.rank_by = rank_by
        elif split.rank_by in ranking.BOP or was_2d:  # --replace: the new bundle needs them
            ranking.check_rank_by(split.rank_by, scoring.load_bundle(bundle))
        split.gt_hidden = not public_gt
        if quota_per_day is not None:
            split.quota_per_day = quota_per_day
        session.flush()
        for warning in repo.check_gt_visibility(session, split):  # raises on a mix
            click.echo(f"warning: {warning}", err=True)
        split.ranked_at = None  # the stored ranking is redone (rounding, metric) at next view
        session.commit()
        click.echo(f"split {split.name!r} -> bundle {split.bundle_sha256[:12]}, ranked by "
                   f"{split.rank_by or 'iadd'}")


@main.command("add-team")
@common
@click.argument("name")
@click.option("--new-token", is_flag=True,
              help="Issue a new token for an existing team; its old tokens are revoked.")
@click.option("--keep-old", is_flag=True, help="With --new-token: keep the old tokens.")
@friendly_errors
def add_team(data_dir, db_url, name, new_token, keep_old):
    """Create a team and print its API token (shown once; only its hash is stored)."""
    _need_stack()
    from u6d_bench.leaderboard.storage import make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo

    settings = _settings(data_dir, db_url)
    engine = _engine(settings)
    with make_sessionmaker(engine)() as session:
        if new_token:
            team = repo.get_team(session, name)
            if team is None:
                raise U6DError(f"no team {name!r}", hint="create it without --new-token")
            token = repo.issue_token(session, team)
            if not keep_old:
                keep = repo.authenticate(session, token)
                n = repo.revoke_tokens(session, team, keep_id=keep.id)
                click.echo(f"revoked {n} old token(s) of {name!r}", err=True)
        else:
            team, token = repo.create_team(session, name)
        session.commit()
    click.echo(token)


@main.command("revoke-token")
@common
@click.argument("team_name")
@click.option("--prefix", default=None,
              help="Revoke only the token starting with this (e.g. u6d_AbCdEf); default all.")
@friendly_errors
def revoke_token(data_dir, db_url, team_name, prefix):
    """Revoke a team's API tokens (and end the web sessions logged in with them)."""
    _need_stack()
    from u6d_bench.leaderboard.storage import make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo

    settings = _settings(data_dir, db_url)
    engine = _engine(settings)
    with make_sessionmaker(engine)() as session:
        team = repo.get_team(session, team_name)
        if team is None:
            raise U6DError(f"no team {team_name!r}", hint="check the name (add-team made it)")
        n = repo.revoke_tokens(session, team, prefix=prefix)
        session.commit()
    if n == 0:
        raise U6DError(f"no active token of {team_name!r}"
                       + (f" starts with {prefix!r}" if prefix else ""))
    click.echo(f"revoked {n} token(s) of {team_name!r}")


if __name__ == "__main__":
    main()
