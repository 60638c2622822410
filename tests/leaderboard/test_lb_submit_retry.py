"""`u6d-submit` comes back after a 503/507 (overload, full disk) instead of giving up.

The server answers those with Retry-After and stores nothing (tests/leaderboard/
test_lb_infra.py), so the same upload again is safe. The server here is an
``httpx.MockTransport`` (no network); ``time.sleep`` is recorded, not slept.
"""

from __future__ import annotations

import pytest

pytest.importorskip("httpx")

from click.testing import CliRunner  # noqa: E402

from u6d_bench.cli import submit  # noqa: E402

TOKEN = "u6d_" + "a" * 43
ACCEPTED = {"id": 7, "sha256": "ab" * 32, "status": "queued", "url": "http://lb.invalid/s/7"}


@pytest.fixture
def serve(monkeypatch):
    """serve(answers) -> (posts, sleeps): the server answers uploads from ``answers`` in
    order, each ``(status, retry_after or None)``."""
    import httpx

    def make(answers):
        posts: list[int] = []
        sleeps: list[float] = []

        def handler(request: httpx.Request) -> httpx.Response:
            request.read()
            posts.append(1)
            status, retry = answers[min(len(posts), len(answers)) - 1]
            headers = {} if retry is None else {"Retry-After": retry}
            doc = ACCEPTED if status < 400 else {"detail": "the server is busy"}
            return httpx.Response(status, json=doc, headers=headers)

        real = httpx.Client
        monkeypatch.setattr(httpx, "Client",
                            lambda *a, **k: real(*a, transport=httpx.MockTransport(handler),
                                                 **k))
        monkeypatch.setattr(submit.time, "sleep", sleeps.append)
        return posts, sleeps

    return make


def _run(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text("scene_id,im_id,obj_id,score,R,t,time\n")
    return CliRunner().invoke(submit.main, [
        str(f), "--split", "tiny", "--server", "http://lb.invalid", "--method", "m",
        "--no-validate", "--no-wait"], env={"U6D_TOKEN": TOKEN, "U6D_TOKEN_FILE": None})


def test_busy_then_accepted(tmp_path, serve):
    posts, sleeps = serve([(503, "3"), (507, "7"), (202, None)])
    r = _run(tmp_path)
    assert r.exit_code == 0, r.output
    assert len(posts) == 3 and sleeps == [3.0, 7.0]
    assert "retrying in 3 s (attempt 2 of 5)" in r.output
    assert "accepted: submission 7" in r.output and ACCEPTED["url"] in r.output


def test_busy_throughout_gives_up_with_a_clear_error(tmp_path, serve):
    posts, sleeps = serve([(503, "not-a-number")])
    r = _run(tmp_path)
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert len(posts) == submit.BUSY_ATTEMPTS and sleeps == [5.0] * (submit.BUSY_ATTEMPTS - 1)
    assert "stayed busy (HTTP 503)" in r.output and "nothing was stored" in r.output


def test_retry_after_is_bounded(tmp_path, serve):
    posts, sleeps = serve([(503, "100000"), (503, "0"), (202, None)])
    assert _run(tmp_path).exit_code == 0
    assert sleeps == [submit.MAX_RETRY_AFTER_S, 1.0]


def test_other_refusals_are_not_retried(tmp_path, serve):
    posts, _ = serve([(413, None)])
    r = _run(tmp_path)
    assert r.exit_code == 2 and len(posts) == 1 and "HTTP 413" in r.output
