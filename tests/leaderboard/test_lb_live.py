"""Load and faults against real processes: `u6d-leaderboard serve` + `worker`s.

20 concurrent uploads from several teams -> 20 stored, 20 scored, none lost or crossed;
a worker killed (SIGKILL) in the middle of a job -> the job is finished after restart.
Both on SQLite and on PostgreSQL (where workers claim with FOR UPDATE SKIP LOCKED).
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import lb_helpers
import lb_stack
import pytest

lb_stack.require_stack()

httpx = pytest.importorskip("httpx")


def _post(url, token, path, method, public=True):
    with open(path, "rb") as f:
        return httpx.post(f"{url}/api/v1/submissions", headers={"Authorization": f"Bearer {token}"},
                          data={"split": "tiny", "method": method,
                                "public": "true" if public else "false"},
                          files={"file": (path.name, f, "text/csv")}, timeout=120)


def _get(url, token, path):
    return httpx.get(url + path, headers={"Authorization": f"Bearer {token}"}, timeout=60)


def test_twenty_concurrent_uploads(live, procs, bundle):
    url, tmp = live["url"], live["tmp"]
    tok = {t: live["team"](t) for t in ("red", "green", "blue", "gold")}
    jobs = []
    for i in range(20):
        team = list(tok)[i % 4]
        f = lb_helpers.results_csv(bundle, tmp / f"{team}-{i}.csv", noise_mm=0.5 * i, seed=i,
                                   drop=i % 3)
        jobs.append((team, f, f"{team}-method-{i}", i % 5 != 0))
    # two workers compete for the queue while the uploads arrive
    for k in range(2):
        procs.append(lb_helpers.start_worker(
            live["data"], live["db"], tmp / f"worker{k}.log", "--scorer", "lb_scorer:score"))
    with ThreadPoolExecutor(20) as pool:
        responses = list(pool.map(lambda j: _post(url, tok[j[0]], j[1], j[2], j[3]), jobs))
    assert [r.status_code for r in responses] == [202] * 20, [r.text for r in responses]
    subs = [r.json() for r in responses]
    assert len({s["id"] for s in subs}) == 20

    def all_done():
        states = [_get(url, tok[j[0]], f"/api/v1/submissions/{s['id']}").json()["status"]
                  for j, s in zip(jobs, subs)]
        return all(x in ("scored", "failed") for x in states)

    lb_helpers.wait_for(all_done, timeout=150, every=0.5, what="20 submissions scored")
    from lb_scorer import scorer

    from u6d_bench.leaderboard.scoring import headline

    for k, ((team, f, method, public), s) in enumerate(zip(jobs, subs)):
        doc = _get(url, tok[team], f"/api/v1/submissions/{s['id']}").json()
        assert doc["status"] == "scored", doc
        assert doc["team"] == team and doc["method"] == method and doc["public"] == public
        assert doc["sha256"] == hashlib.sha256(f.read_bytes()).hexdigest()
        blob = live["data"] / "submissions" / "sha256" / doc["sha256"][:2] / \
            f"{doc['sha256']}.csv"
        assert blob.read_bytes() == f.read_bytes()
        # the scores are this file's scores, not another upload's: the evaluator records
        # the checksum of the file it scored and how many GT instances it found missing
        full = _get(url, tok[team], f"/api/v1/submissions/{s['id']}/scores").json()
        assert full["results"]["sha256"] == doc["sha256"]
        assert full["counts"]["missing"] == k % 3  # results_csv(drop=i % 3)
        if k % 7 == 0:  # and a few recomputed here from scratch
            ref = headline(scorer()(f, bundle)[0])
            # the split's GT is hidden: headline AUCs are rounded to 0.01
            assert doc["scores"]["iadd"] == pytest.approx(round(ref["iadd"], 2), abs=1e-9)
    for team in tok:
        mine = _get(url, tok[team], "/api/v1/submissions").json()
        assert sorted(m["method"] for m in mine) == sorted(j[2] for j in jobs if j[0] == team)
    board = [e for e in httpx.get(f"{url}/api/v1/splits/tiny/leaderboard").json()["entries"]
             if e["team"] in tok]
    assert len(board) == sum(j[3] for j in jobs)
    iadd = [e["scores"]["iadd"] for e in board]
    assert iadd == sorted(iadd, reverse=True)
    # each job was scored exactly once (no double claims)
    logs = "".join(p.text() for p in procs)
    for s in subs:
        assert logs.count(f"submission {s['id']}: scored") == 1


def test_worker_killed_mid_job_is_finished_after_restart(live, procs, bundle):
    url, tmp = live["url"], live["tmp"]
    tok = {"red": live["team"]("crash-team")}
    f = lb_helpers.results_csv(bundle, tmp / "crash.csv", noise_mm=3.3)
    sub = _post(url, tok["red"], f, "crash-test").json()
    flag = tmp / "scoring.flag"
    slow = lb_helpers.start_worker(live["data"], live["db"], tmp / "slow.log",
                                   "--scorer", "lb_slow_scorer:score", "--lease", "1",
                                   env={"U6D_TEST_SCORING_FLAG": str(flag),
                                        "U6D_TEST_SCORING_SLEEP": "60"})
    procs.append(slow)
    lb_helpers.wait_for(flag.exists, timeout=60, what="the worker to start scoring")
    # the replacement starts while the first one still holds the job (and its heartbeat):
    # it must leave the job alone until the first one is gone and its lease has run out
    fresh = lb_helpers.start_worker(live["data"], live["db"], tmp / "fresh.log",
                                    "--scorer", "lb_scorer:score", "--lease", "1")
    procs.append(fresh)
    assert _get(url, tok["red"], f"/api/v1/submissions/{sub['id']}").json()["status"] == \
        "scoring"
    slow.kill()  # SIGKILL: no cleanup, no goodbye
    assert "scored" not in slow.text()

    def scored():
        d = _get(url, tok["red"], f"/api/v1/submissions/{sub['id']}").json()
        return d if d["status"] == "scored" else None

    doc = lb_helpers.wait_for(scored, timeout=90, every=0.3, what="re-claimed job scored")
    assert doc["scores"]["iadd"] is not None
    assert "attempt 2" in fresh.text()


@pytest.mark.parametrize("live", ["sqlite"], indirect=True)  # the client does not see the DB
def test_cli_submit_end_to_end(live, procs, bundle, bundle_path):
    """`u6d-submit` validates, uploads, waits and prints the scores and the page URL."""
    url, tmp = live["url"], live["tmp"]
    tok = {"blue": live["team"]("cli-team")}
    procs.append(lb_helpers.start_worker(live["data"], live["db"], tmp / "w.log",
                                                 "--scorer", "lb_scorer:score"))
    f = lb_helpers.results_csv(bundle, tmp / "cli.csv", noise_mm=2.2)
    cmd = [sys.executable, "-m", "u6d_bench.cli.submit", str(f), "--split", "tiny",
           "--server", url, "--token", tok["blue"], "--method", "cli-method",
           "--poll", "0.3", "--timeout", "120", "--bundle", str(bundle_path)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=lb_helpers.env_for_subprocess(),
                         cwd=lb_helpers.REPO, timeout=200)
    assert out.returncode == 0, out.stderr
    assert "IADD" in out.stdout and "/submissions/" in out.stdout
    assert f"validated cli.csv against bundle {bundle.sha256[:12]}" in out.stderr
    assert "scored" in out.stderr
    # the same file again is recognised
    again = subprocess.run(cmd + ["--no-wait"], capture_output=True, text=True,
                           env=lb_helpers.env_for_subprocess(), cwd=lb_helpers.REPO, timeout=200)
    assert again.returncode == 0 and "already submitted" in again.stderr
    # an invalid file is stopped locally, before any upload
    bad = tmp / "bad.csv"
    bad.write_text(f.read_text().replace("0.9,", "nan,", 1))
    out = subprocess.run(cmd[:3] + [str(bad)] + cmd[4:], capture_output=True, text=True,
                         env=lb_helpers.env_for_subprocess(), cwd=lb_helpers.REPO, timeout=200)
    assert out.returncode == 1 and "not uploaded" in out.stderr
    mine = _get(url, tok["blue"], "/api/v1/submissions").json()
    assert [m["method"] for m in mine] == ["cli-method"]
    # a wrong token is a clear one-line error
    out = subprocess.run(cmd[:-10] + ["--token", "u6d_nope", "--method", "x", "--no-wait"],
                         capture_output=True, text=True, env=lb_helpers.env_for_subprocess(),
                         cwd=lb_helpers.REPO, timeout=200)
    last = out.stderr.strip().splitlines()[-1]
    assert out.returncode == 2 and last.startswith("error:") and "401" in last
