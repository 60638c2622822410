"""An upload costs bounded work (issue 23: H4, M3, M4), on SQLite and PostgreSQL.

- H4: a gzip of a header and 100,000 one-token lines is refused with the first 100
  errors and the count of all; past the validation time limit the upload is refused
  with a message that says so.
- M3: a header of 20,000 columns is refused with one error.
- M4: a gzip bomb is refused the moment it inflates past 50 times what was received
  (plus 16 MB), with at most that on disk, not the CSV limit (5 x the upload limit).
"""

from __future__ import annotations

import gzip

import lb_stack
import pytest

lb_stack.require_stack()

HEADER = "scene_id,im_id,obj_id,score,R,t,time\n"


@pytest.fixture
def bounded(tmp_path, bundle_path, db_url):
    """An app with a 4 MB upload limit and a 200 MB CSV limit, and a team's headers."""
    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import app as app_module
    from u6d_bench.leaderboard import migrate
    from u6d_bench.leaderboard.config import make_settings
    from u6d_bench.leaderboard.storage import make_engine, make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo

    def make(**kw):
        st = make_settings(tmp_path / "data", db_url, secret=b"b", max_upload_bytes=4 << 20,
                           max_csv_bytes=200 << 20, **kw)
        engine = make_engine(st.database_url)
        migrate.upgrade(engine, lock_dir=st.data_dir)
        with make_sessionmaker(engine)() as s:
            if repo.get_split(s, "tiny") is None:
                repo.add_split(s, st.bundle_dir, bundle_path).quota_per_day = 10**6
            _, token = repo.create_team(s, f"t{len(made)}")
            s.commit()
        made.append(engine)
        return TestClient(app_module.create_app(st, engine=engine)), \
            {"Authorization": f"Bearer {token}"}, st

    made: list = []
    yield make
    for e in made:
        e.dispose()


def _post(client, headers, name, data: bytes):
    return client.post("/api/v1/submissions", headers=headers,
                       data={"split": "tiny", "method": "m"},
                       files={"file": (name, data, "application/gzip")})


def test_h4_many_malformed_lines_refused_with_the_first_100(bounded):
    client, h, _ = bounded()
    n = 100_000
    with client:
        r = _post(client, h, "h4.csv.gz", gzip.compress((HEADER + "1\n" * n).encode()))
    assert r.status_code == 422, r.text
    body = r.json()
    assert len(body["errors"]) == 100 and body["errors"][0]["line"] == 2
    assert f"{n} errors (the first 100 listed)" in body["detail"]
    assert f"{n - 100} more findings not kept" in body["report"]


def test_h4_validation_time_limit_refuses_and_says_so(bounded):
    client, h, _ = bounded(validation_timeout_s=0.0)
    with client:
        r = _post(client, h, "h4.csv.gz", gzip.compress((HEADER + "1\n" * 5000).encode()))
    assert r.status_code == 422, r.text
    assert any("time limit" in e["message"] for e in r.json()["errors"])


def test_m3_a_huge_header_is_refused_with_one_error(bounded):
    client, h, _ = bounded()
    wide = ",".join(f"c{i}" for i in range(20_000)) + "\n1,0,1,0.9,1 0 0 0 1 0 0 0 1,1 2 3,1\n"
    with client:
        r = _post(client, h, "wide.csv.gz", gzip.compress(wide.encode()))
    assert r.status_code == 422, r.text
    errors = r.json()["errors"]
    assert len(errors) == 1 and "20000 comma-separated fields" in errors[0]["message"]


def test_m4_gzip_bomb_refused_before_the_csv_limit_is_on_disk(bounded, monkeypatch):
    """Before: the bomb was inflated to the CSV limit (5 x the upload limit) in data/tmp
    before the 413; five concurrent 1 MB uploads put 4.8 GB there."""
    from u6d_bench.leaderboard import scoring

    client, h, st = bounded()
    on_disk = [0]
    feed = scoring.Gunzip.feed

    def watched(self, data):  # the spool's size whenever the next chunk is inflated
        for out in feed(self, data):
            on_disk[0] = max(on_disk[0], sum(f.stat().st_size for f in st.tmp_dir.glob("*.csv")))
            yield out

    monkeypatch.setattr(scoring.Gunzip, "feed", watched)
    # 170 gzip members of 1.3 MB of CSV each (read one after another, as gzip does):
    # 220 MB of CSV in 430 KB
    member = gzip.compress(b"1,0,1,0.9\n" * (1 << 17), compresslevel=9, mtime=0)
    bomb = member * 170
    assert len(bomb) < 1 << 20
    with client:
        r = _post(client, h, "bomb.csv.gz", bomb)
    assert r.status_code == 413, r.text
    assert "gzip bomb" in r.json()["detail"]
    bound = st.max_gzip_ratio * len(bomb) + scoring.GZIP_SLACK_BYTES + (2 << 20)
    assert 0 < on_disk[0] <= bound < st.max_csv_bytes / 4, (on_disk[0], bound)
    assert not list(st.tmp_dir.glob("*.csv"))  # and no spool is left there (the process's
    # lock file, storage.spool, stays)


def test_m4_ordinary_gzip_uploads_pass(bounded, bundle, tmp_path):
    import lb_helpers

    client, h, _ = bounded()
    f = lb_helpers.results_csv(bundle, tmp_path / "r.csv", gz=True)
    with client:
        r = _post(client, h, "r.csv.gz", f.read_bytes())
    assert r.status_code == 202, r.text
