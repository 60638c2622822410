"""`u6d-submit` keeps the token out of the process list (issue 23, L6).

Before: the token could only come from ``--token`` (or ``U6D_TOKEN``), and ``--token``
put it in ``ps`` for every user of the machine without a word. Now it is read from
``U6D_TOKEN`` or a file (``--token-file``, ``U6D_TOKEN_FILE``), ``--token`` warns, and
``--help`` says so. The server is an ``httpx.MockTransport`` that records the token each
request carried and answers 401 (no network, no leaderboard stack needed).
"""

from __future__ import annotations

import pytest

pytest.importorskip("httpx")

from click.testing import CliRunner  # noqa: E402

from u6d_bench.cli import submit  # noqa: E402

TOKEN = "u6d_" + "a" * 43


@pytest.fixture
def server(monkeypatch):
    """The Authorization headers the (mock) server saw."""
    import httpx

    seen: list[str] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("authorization", ""))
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
    assert server == [f"Bearer {TOKEN}"] and not _warned(r)
    assert "HTTP 401" in r.output


def test_token_on_the_command_line_warns(tmp_path, server):
    r = _run(tmp_path, "--token", TOKEN)
    assert server == [f"Bearer {TOKEN}"]
    assert _warned(r) and "U6D_TOKEN" in r.output and "--token-file" in r.output


@pytest.mark.parametrize("how", ["option", "env"])
def test_token_from_a_file(tmp_path, server, how):
    tf = tmp_path / "token"
    tf.write_text(f"  {TOKEN}\n# a comment line\n")
    tf.chmod(0o600)
    args, env = (["--token-file", str(tf)], None) if how == "option" else \
        ([], {"U6D_TOKEN_FILE": str(tf)})
    r = _run(tmp_path, *args, env=env)
    assert server == [f"Bearer {TOKEN}"], r.output
    assert not _warned(r) and "open to other users" not in r.output


def test_token_file_open_to_others_warns_and_the_option_beats_the_env(tmp_path, server):
    tf = tmp_path / "token"
    tf.write_text(TOKEN + "\n")
    tf.chmod(0o644)
    r = _run(tmp_path, "--token-file", str(tf), env={"U6D_TOKEN": "u6d_from_env"})
    assert server == [f"Bearer {TOKEN}"]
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
    assert server == []  # nothing was sent


def test_help_says_where_the_token_should_come_from():
    text = CliRunner().invoke(submit.main, ["--help"]).output
    assert "U6D_TOKEN" in text and "--token-file" in text and "process list" in text
