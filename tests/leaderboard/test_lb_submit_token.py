"""`u6d-submit` keeps the token out of the process list (issue 23, L6).

Before: the token could only come from ``--token`` (or ``U6D_TOKEN``), and ``--token``
put it in ``ps`` for every user of the machine without a word. Now it is read from
``U6D_TOKEN`` or a file (``--token-file``, ``U6D_TOKEN_FILE``), ``--token`` warns, and
``--help`` says so. The server is an ``httpx.MockTransport`` that records the token each
request carried and answers 401 (no network, no leaderboard stack needed).
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("httpx")

from click.testing import CliRunner  # noqa: E402

from u6d_bench.cli import submit  # noqa: E402

TOKEN = "u6d_" + "a" * 43


@pytest.fixture
def server(monkeypatch):
    """What the (mock) server saw: ``.auth`` (Authorization headers), ``.bodies``."""
    import httpx

    seen = SimpleNamespace(auth=[], bodies=[])

    def handler(request: httpx.Request) -> httpx.Response:
        seen.auth.append(request.headers.get("authorization", ""))
        seen.bodies.append(request.read())
        return httpx.Response(401, json={"detail": "invalid token"})

    real = httpx.Client

    def client(*a, **k):
        return real(*a, transport=httpx.MockTransport(handler), **k)

    monkeypatch.setattr(httpx, "Client", client)
    return seen


def _run(tmp_path, *args, env=None):
    f = tmp_path / "r.csv"
    f.write_text("scene_id,im_id,obj_id,score,R,t,time\n")
    base = [str(f), "--split", "tiny", "--server", "http://lb.invalid", "--method", "m",
            "--no-validate", "--no-wait"]
    env = {"U6D_TOKEN": None, "U6D_TOKEN_FILE": None, **(env or {})}
    return CliRunner().invoke(submit.main, base + list(args), env=env)


def _warned(result) -> bool:
    return "visible to every user" in result.output


def test_token_from_the_environment_without_a_warning(tmp_path, server):
    r = _run(tmp_path, env={"U6D_TOKEN": TOKEN})
    assert server.auth == [f"Bearer {TOKEN}"] and not _warned(r)
    assert "HTTP 401" in r.output


def test_token_on_the_command_line_warns(tmp_path, server):
    r = _run(tmp_path, "--token", TOKEN)
    assert server.auth == [f"Bearer {TOKEN}"]
    assert _warned(r) and "U6D_TOKEN" in r.output and "--token-file" in r.output


@pytest.mark.parametrize("how", ["option", "env"])
def test_token_from_a_file(tmp_path, server, how):
    tf = tmp_path / "token"
    tf.write_text(f"  {TOKEN}\n# a comment line\n")
    tf.chmod(0o600)
    args, env = (["--token-file", str(tf)], None) if how == "option" else \
        ([], {"U6D_TOKEN_FILE": str(tf)})
    r = _run(tmp_path, *args, env=env)
    assert server.auth == [f"Bearer {TOKEN}"], r.output
    assert not _warned(r) and "open to other users" not in r.output


def test_token_file_open_to_others_warns_and_the_option_beats_the_env(tmp_path, server):
    tf = tmp_path / "token"
    tf.write_text(TOKEN + "\n")
    tf.chmod(0o644)
    r = _run(tmp_path, "--token-file", str(tf), env={"U6D_TOKEN": "u6d_from_env"})
    assert server.auth == [f"Bearer {TOKEN}"]
    assert "open to other users" in r.output and "chmod 600" in r.output


def test_token_errors_are_clear(tmp_path, server):
    r = _run(tmp_path)
    assert r.exit_code == 2 and "no token" in r.output and "U6D_TOKEN" in r.output
    empty = tmp_path / "empty"
    empty.write_text("\n\n")
    r = _run(tmp_path, "--token-file", str(empty))
    assert r.exit_code == 2 and "token file is empty" in r.output and str(empty) in r.output
    r = _run(tmp_path, "--token-file", str(tmp_path / "missing"))
    assert r.exit_code == 2 and "cannot read the token file" in r.output
    r = _run(tmp_path, "--token", TOKEN, "--token-file", str(empty))
    assert r.exit_code == 2 and "not both" in r.output
    assert server.auth == []  # nothing was sent


def test_help_says_where_the_token_should_come_from():
    text = CliRunner().invoke(submit.main, ["--help"]).output
    assert "U6D_TOKEN" in text and "--token-file" in text and "process list" in text


def test_a_file_the_server_would_take_for_a_gzip_bomb_is_sent_plain(tmp_path, server):
    """The server refuses a gzip inflating over 50 times plus 16 MB (issue 23, M4); a
    result file of repeated placeholder rows compresses that well, so it goes plain."""
    row = b"1,0,1,-1,1 0 0 0 1 0 0 0 1,0 0 0,-1\n"
    f = tmp_path / "same.csv"
    f.write_bytes(b"scene_id,im_id,obj_id,score,R,t,time\n" + row * (20_000_000 // len(row)))
    r = CliRunner().invoke(submit.main, [str(f), "--split", "tiny", "--server",
                                         "http://lb.invalid", "--method", "m", "--no-validate",
                                         "--no-wait"], env={"U6D_TOKEN": TOKEN})
    assert server.auth == [f"Bearer {TOKEN}"], r.output
    body = server.bodies[0]
    assert b'filename="same.csv"' in body and b"text/csv" in body and row * 3 in body
    ordinary = tmp_path / "r.csv"  # an ordinary file is still gzipped
    ordinary.write_text("scene_id,im_id,obj_id,score,R,t,time\n")
    CliRunner().invoke(submit.main, [str(ordinary), "--split", "tiny", "--server",
                                     "http://lb.invalid", "--method", "m", "--no-validate",
                                     "--no-wait"], env={"U6D_TOKEN": TOKEN})
    assert b'filename="r.csv.gz"' in server.bodies[1]
