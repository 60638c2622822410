"""H4 of issue 23 reproduced on loopback, bounded and memory-capped.

The attack: a 15 KB gzip of a header and 8,000,000 one-token lines grew the server from
95 MB to 5.9 GB (about 0.73 KB per bad line: a Problem kept for every line). Here the
same file with 1,000,000 lines (3 KB) goes to a real ``u6d-leaderboard serve`` over
loopback, whose address space is capped (``prlimit``) so that a regression cannot take
the host down. Before the fix the server's peak RSS grew by about 730 MB (or it died at
the cap); now it answers 422 with the first 100 errors and the count of all, and its
peak RSS (``VmHWM``) grows by a bounded amount, far below one byte per bad line's
Problem.
"""

from __future__ import annotations

import gzip
import resource

import lb_helpers
import lb_stack
import pytest

lb_stack.require_stack()

N_LINES = 1_000_000
#: What the server's peak RSS may grow by (bytes): chunks and the file's text; a kept
#: Problem per line was ~730 MB for these lines
MAX_GROWTH = 250 << 20


def _status_kb(pid: int, key: str) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise KeyError(key)


@pytest.fixture
def capped_server(tmp_path, bundle_path):
    """A `serve` process on loopback with split `tiny`, a team, and its address space
    capped at what it uses when idle plus 1.5 GB."""
    from u6d_bench.leaderboard.config import make_settings

    st = make_settings(tmp_path / "data", None)
    engine, _, (token,) = lb_helpers.open_store(st, bundle_path, ["h4"])
    engine.dispose()
    server, url = lb_helpers.start_server(st.data_dir, None, tmp_path / "server.log")
    try:
        pid = server.p.pid
        cap = _status_kb(pid, "VmSize") * 1024 + (1536 << 20)
        resource.prlimit(pid, resource.RLIMIT_AS, (cap, cap))
        yield url, token, pid, server
    finally:
        server.kill()


def test_h4_many_bad_lines_over_loopback_cost_bounded_memory(capped_server):
    import httpx

    url, token, pid, server = capped_server
    body = gzip.compress(("scene_id,im_id,obj_id,score,R,t,time\n" + "1\n" * N_LINES)
                         .encode(), 9)
    assert len(body) < 10_000
    with httpx.Client(base_url=url, timeout=300) as c:
        c.get("/healthz")
        before = _status_kb(pid, "VmHWM") * 1024
        r = c.post("/api/v1/submissions", headers={"Authorization": f"Bearer {token}"},
                   data={"split": "tiny", "method": "h4"},
                   files={"file": ("h4.csv.gz", body, "application/gzip")})
    assert server.p.poll() is None, server.text()[-2000:]
    grown = _status_kb(pid, "VmHWM") * 1024 - before
    assert r.status_code == 422, r.text[:500]
    out = r.json()
    assert len(out["errors"]) == 100 and out["errors"][0]["line"] == 2
    assert f"{N_LINES} errors (the first 100 listed)" in out["detail"]
    assert grown < MAX_GROWTH, f"peak RSS grew by {grown / 1e6:.0f} MB"
