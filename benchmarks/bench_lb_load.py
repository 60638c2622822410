"""Load on a real leaderboard: N concurrent uploads against `u6d-leaderboard serve` with
two `worker` processes, on SQLite or on PostgreSQL (a throwaway cluster on loopback).

Every upload is a different file (the tiny test bundle's GT, moved by a per-upload
noise), spread over teams so that no token's rate limit is the bottleneck. All N
clients send at once (a barrier), and a client told 503/507 comes back after the
``Retry-After`` it was given (at most ``--max-tries`` times). Then the queue is drained and
the database and the worker logs are read.

Reported:

- first answers: how many 202, 503, 507, 500, other, at the first try;
- % 500 of all answers (first tries and retries);
- lost: uploads answered 202 whose submission is not in the database, not scored at
  the end, or scored from other bytes (the stored SHA-256 against the file sent);
- scored twice: jobs that a worker log records as scored more than once, or
  submissions with more than one job;
- p50 / p95 / max of the time from the first send to the 202 (retries included), and
  p95 of a single request.

    flock /tmp/u6d-heavy.lock python benchmarks/bench_lb_load.py --db sqlite
    flock /tmp/u6d-heavy.lock python benchmarks/bench_lb_load.py --db postgresql

Prints the figures with ``uptime`` and the machine; record them in docs/performance.md.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import re
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests" / "leaderboard"))

import lb_helpers  # noqa: E402  (the tests' bundle, PostgreSQL cluster and processes)


def _setup(tmp: Path, db: str, n_teams: int):
    """Data dir and database with split ``tiny`` (no quota) and ``n_teams`` tokens."""
    from u6d_bench.datasets.bundle import load_bundle
    from u6d_bench.leaderboard.config import make_settings

    cluster, url = None, None
    if db == "postgresql":
        cluster = lb_helpers.PostgresCluster().start()
        url = cluster.create_database("load")
    bundle_path = lb_helpers.make_bundle(tmp / "tiny.u6d")
    st = make_settings(tmp / "data", url)
    engine, _, tokens = lb_helpers.open_store(st, bundle_path,
                                              [f"load-{i:03d}" for i in range(n_teams)])
    return cluster, url, st, engine, load_bundle(bundle_path), tokens


def _client(url: str, token: str, path: Path, i: int, barrier: threading.Barrier,
            max_tries: int) -> dict:
    """One upload, retried after Retry-After on 503/507; its answers and timings."""
    import httpx

    data = path.read_bytes()
    out: dict = {"codes": [], "attempt_s": [], "sha256": hashlib.sha256(data).hexdigest()}
    barrier.wait()
    t0 = time.perf_counter()
    for _ in range(max_tries):
        t = time.perf_counter()
        try:
            r = httpx.post(f"{url}/api/v1/submissions",
                           headers={"Authorization": f"Bearer {token}"},
                           data={"split": "tiny", "method": f"load-{i}", "public": "true"},
                           files={"file": (path.name, data, "text/csv")}, timeout=600)
            code, retry = r.status_code, r.headers.get("retry-after")
        except httpx.HTTPError as e:  # a dropped connection counts as an error answer
            code, retry, r = f"{type(e).__name__}", None, None
        out["attempt_s"].append(time.perf_counter() - t)
        out["codes"].append(code)
        if code in (503, 507) and retry and retry.isdigit():
            time.sleep(int(retry))
            continue
        break
    out["total_s"] = time.perf_counter() - t0
    if out["codes"][-1] == 202 and r is not None:
        out["id"] = r.json()["id"]
    return out


def _outcome(engine, answers: list[dict], logs: str) -> dict:
    """Lost and doubled, read from the database and the worker logs."""
    from sqlalchemy import func, select

    from u6d_bench.leaderboard.storage.models import Job, Submission

    acked = [a for a in answers if "id" in a]
    from sqlalchemy.orm import Session

    with Session(engine) as s:
        subs = {x.id: x for x in s.scalars(select(Submission).where(
            Submission.id.in_([a["id"] for a in acked])))}
        jobs_per_sub = dict(s.execute(select(Job.submission_id, func.count(Job.id))
                                      .group_by(Job.submission_id)).all())
    lost = [a["id"] for a in acked if a["id"] not in subs
            or subs[a["id"]].status != "scored" or subs[a["id"]].sha256 != a["sha256"]]
    scored = Counter(re.findall(r"job (\d+): scored", logs))
    doubled_jobs = [j for j, n in scored.items() if n > 1]
    doubled_subs = [i for i, n in jobs_per_sub.items() if n > 1 and i in subs]
    return {"acked": len(acked), "lost": lost, "doubled": doubled_jobs + doubled_subs,
            "statuses": Counter(x.status for x in subs.values()),
            "scored_events": sum(scored.values())}  # == acked: the log pattern is read


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--db", choices=("sqlite", "postgresql"), default="sqlite")
    ap.add_argument("--uploads", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--teams", type=int, default=20,
                    help="tokens the uploads are spread over (rate burst 60 per token)")
    ap.add_argument("--max-tries", type=int, default=20)
    ap.add_argument("--drain-timeout", type=float, default=1800.0, help="seconds")
    ap.add_argument("--work", type=Path, default=None, help="keep the data dir here")
    args = ap.parse_args()

    tmp = Path(args.work or tempfile.mkdtemp(prefix="u6d-load-"))
    tmp.mkdir(parents=True, exist_ok=True)
    cluster, url, st, engine, bundle, tokens = _setup(tmp, args.db, args.teams)
    procs = []
    try:
        server, base = lb_helpers.start_server(st.data_dir, url, tmp / "server.log")
        procs.append(server)
        for k in range(args.workers):
            procs.append(lb_helpers.start_worker(st.data_dir, url, tmp / f"worker{k}.log"))
        files = [lb_helpers.results_csv(bundle, tmp / f"up{i:04d}.csv",
                                        noise_mm=0.1 + 0.01 * i, seed=i)
                 for i in range(args.uploads)]
        barrier = threading.Barrier(args.uploads)
        t0 = time.perf_counter()
        with ThreadPoolExecutor(args.uploads) as ex:
            answers = list(ex.map(
                lambda i: _client(base, tokens[i % len(tokens)], files[i], i, barrier,
                                  args.max_tries), range(args.uploads)))
        upload_wall = time.perf_counter() - t0
        acked = {a["id"] for a in answers if "id" in a}

        def drained() -> bool:
            from sqlalchemy import select
            from sqlalchemy.orm import Session

            from u6d_bench.leaderboard.storage.models import Submission

            with Session(engine) as s:
                left = s.scalars(select(Submission.id).where(
                    Submission.id.in_(acked),
                    Submission.status.in_(("queued", "scoring")))).all()
            return not left

        lb_helpers.wait_for(drained, timeout=args.drain_timeout, every=1.0,
                            what="the queue drained")
        drain_wall = time.perf_counter() - t0
        for p in procs[1:]:
            p.stop()
        logs = "".join(p.text() for p in procs[1:])
        res = _outcome(engine, answers, logs)
    finally:
        for p in procs:
            p.kill()
        engine.dispose()
        if cluster is not None:
            cluster.stop()

    every = [c for a in answers for c in a["codes"]]
    first = Counter(str(a["codes"][0]) for a in answers)
    final = Counter(str(a["codes"][-1]) for a in answers)
    n500 = sum(1 for c in every if c == 500)
    tot = np.array([a["total_s"] for a in answers if "id" in a])
    att = np.array([s for a in answers for s in a["attempt_s"]])
    pg = ""
    if args.db == "postgresql":
        pg = " " + subprocess.run([lb_helpers.find_pg_bin("postgres"), "--version"],
                                  capture_output=True, text=True).stdout.strip()
    print(f"database: {args.db}{pg}; {args.uploads} concurrent uploads, {args.workers} "
          f"workers, {len(tokens)} teams; server: 1 uvicorn process")
    print(f"machine: {platform.node()} {os.cpu_count()} cores; "
          f"{subprocess.run(['uptime'], capture_output=True, text=True).stdout.strip()}")
    print(f"first answers: {dict(first)}; final answers: {dict(final)}; "
          f"requests in all: {len(every)}")
    print(f"500: {n500} of {len(every)} answers ({100.0 * n500 / max(1, len(every)):.1f} %)")
    print(f"acknowledged (202): {res['acked']} of {args.uploads}; lost: {len(res['lost'])} "
          f"{res['lost'][:10]}; scored twice: {len(res['doubled'])} {res['doubled'][:10]}; "
          f"statuses: {dict(res['statuses'])}; 'scored' lines in the worker logs: "
          f"{res['scored_events']}")
    if len(tot):
        print(f"time to 202 (retries included): p50 {np.percentile(tot, 50):.1f} s, "
              f"p95 {np.percentile(tot, 95):.1f} s, max {tot.max():.1f} s; one request: "
              f"p95 {np.percentile(att, 95):.1f} s")
    print(f"all uploads answered in {upload_wall:.1f} s; queue drained at {drain_wall:.1f} s")


if __name__ == "__main__":
    main()
