"""`u6d-submit`: send a result file to a leaderboard and wait for its scores.

    export U6D_TOKEN=u6d_...        # or --token-file ~/.u6d-token (chmod 600)
    u6d-submit results.csv --split novel --server https://lb.example.org \\
        --method "My method" [--description TEXT] [--link URL] [--private]

The token is read from ``U6D_TOKEN`` or from a file (``--token-file`` or
``U6D_TOKEN_FILE``). ``--token TOKEN`` works too, with a warning: a command line is
visible to every user of the machine (``ps``, ``/proc/PID/cmdline``) and lands in the
shell's history.

It validates the file locally first (against the split's bundle when one is registered
here, else the format checks only), uploads it (gzipped on the fly when it is a plain
CSV), shows the upload and scoring progress, and prints the scores and the page URL.
Exit 0 when scored, 1 when rejected or scoring failed, 2 on a usage or connection error.
"""

from __future__ import annotations

import gzip
import io
import sys
import time
from pathlib import Path

import click

from u6d_bench.cli._common import friendly_errors, version_option
from u6d_bench.errors import U6DError

SPINNER = "|/-\\"


def _local_bundle(split: str, bundle_path: Path | None):
    from u6d_bench.datasets import bundle as bundle_mod

    if bundle_path is not None:
        return bundle_mod.load_bundle(bundle_path)
    try:
        return bundle_mod.load_bundle(bundle_mod.find_bundle(split))
    except U6DError:
        return None


#: The server refuses a gzip that inflates more than this many times plus 16 MB (its
#: default ``max_gzip_ratio``, a gzip-bomb guard); a file this compressible is sent plain.
SERVER_GZIP_RATIO = 50.0


def _gzipped(path: Path) -> tuple[bytes, bool]:
    """The body to upload and whether it is gzip: the file gzipped (or as it is if it
    already is), or the plain CSV when it compresses so well (repeated placeholder rows)
    that the server would take the gzip for a bomb."""
    data = path.read_bytes()
    if data[:2] == b"\x1f\x8b":
        return data, True
    gz = gzip.compress(data, compresslevel=6, mtime=0)
    if len(data) > 0.8 * SERVER_GZIP_RATIO * len(gz) + (16 << 20):
        return data, False
    return gz, True


def _token(ctx, token: str | None, token_file: Path | None) -> str:
    """The API token, from ``--token``/``U6D_TOKEN`` or the token file; warns when it came
    on the command line (where other users of the machine see it) or from a file that
    others may read."""
    from click.core import ParameterSource

    on_line = ctx.get_parameter_source("token") == ParameterSource.COMMANDLINE
    file_on_line = ctx.get_parameter_source("token_file") == ParameterSource.COMMANDLINE
    if token is not None and on_line and token_file is not None and file_on_line:
        raise click.UsageError("give the token once: --token or --token-file, not both")
    if token is not None and not on_line and token_file is not None and file_on_line:
        token = None  # a --token-file on the command line wins over U6D_TOKEN
    if token is not None and on_line:
        click.echo("warning: --token on the command line is visible to every user of this "
                   "machine (ps, /proc/PID/cmdline) and stays in your shell history; set "
                   "U6D_TOKEN or use --token-file PATH (chmod 600) instead", err=True)
    if token is None and token_file is not None:
        try:
            text = token_file.read_text(encoding="utf-8")
            mode = token_file.stat().st_mode
        except (OSError, UnicodeDecodeError) as e:
            raise U6DError(f"cannot read the token file ({getattr(e, 'strerror', None) or e})",
                           path=token_file, hint="give a file holding the team's token "
                           "(u6d_...) on its first line") from None
        token = (text.strip().splitlines() or [""])[0].strip()
        if not token:
            raise U6DError("the token file is empty", path=token_file,
                           hint="write the team's token (u6d_...) on its first line")
        if mode & 0o077:
            click.echo(f"warning: the token file {token_file} is open to other users "
                       f"(mode {mode & 0o777:o}): chmod 600 {token_file}", err=True)
    if not token:
        raise click.UsageError("no token: set U6D_TOKEN, or pass --token-file PATH (a file "
                               "holding the token), or --token (visible in ps)")
    return token


class _Progress(io.RawIOBase):
    """A readable file that reports how much of it was read (for the upload bar)."""

    def __init__(self, data: bytes, show) -> None:
        self._buf = io.BytesIO(data)
        self._n = len(data)
        self._show = show

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        n = self._buf.readinto(b)
        self._show(self._buf.tell(), self._n)
        return n


@click.command(context_settings={"help_option_names": ["-h", "--help"]})
@version_option("u6d-submit")
@click.argument("results", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--split", required=True, help="Split name on the server, e.g. novel.")
@click.option("--server", envvar="U6D_SERVER", required=True, metavar="URL",
              help="Leaderboard base URL (env U6D_SERVER).")
@click.option("--token", envvar="U6D_TOKEN", default=None,
              help="Your team's API token. Prefer the env U6D_TOKEN or --token-file: a "
              "token on the command line shows in the process list (ps) to every user of "
              "the machine and in the shell history (a warning says so).")
@click.option("--token-file", envvar="U6D_TOKEN_FILE", default=None, metavar="PATH",
              type=click.Path(dir_okay=False, path_type=Path),
              help="Read the token from this file (its first line; env U6D_TOKEN_FILE); "
              "keep it readable by you only (chmod 600).")
@click.option("--method", required=True, help="Method name shown on the leaderboard.")
@click.option("--description", default="", help="One paragraph about the method.")
@click.option("--link", default="", help="Paper or code URL (http/https).")
@click.option("--private", is_flag=True, help="Only your team sees it.")
@click.option("--bundle", "bundle_path", type=click.Path(exists=True, dir_okay=False,
              path_type=Path), default=None,
              help="Validate locally against this bundle (default: the registered one).")
@click.option("--no-validate", is_flag=True, help="Skip the local check (the server checks).")
@click.option("--no-wait", is_flag=True, help="Return once the file is accepted.")
@click.option("--timeout", default=3600.0, show_default=True, type=float,
              help="Seconds to wait for scoring.")
@click.option("--poll", default=2.0, show_default=True, type=float, hidden=True)
@friendly_errors
def main(results, split, server, token, token_file, method, description, link, private,
         bundle_path, no_validate, no_wait, timeout, poll):
    """Validate RESULTS, upload it to the leaderboard, wait for the scores.

    The token: env U6D_TOKEN, or --token-file PATH (env U6D_TOKEN_FILE); --token on the
    command line is visible to other users of the machine (ps).
    """
    token = _token(click.get_current_context(), token, token_file)
    try:
        import httpx
    except ImportError:
        raise U6DError("u6d-submit needs httpx", hint="pip install 'u6d-bench[leaderboard]'"
                       ) from None
    tty = sys.stderr.isatty()

    if not no_validate:
        from u6d_bench.results import validate_file

        bundle = _local_bundle(split, bundle_path)
        report = validate_file(results, bundle=bundle)
        where = f"against bundle {bundle.sha256[:12]}" if bundle is not None else \
            "(format only: no local bundle for this split)"
        if not report.ok:
            click.echo(report.format(), err=True)
            click.echo("not uploaded: fix the errors above first", err=True)
            sys.exit(1)
        click.echo(f"validated {results.name} {where}: {report.n_rows} rows, "
                   f"{len(report.warnings)} warnings", err=True)

    body, is_gz = _gzipped(results)
    name = results.name if (results.name.endswith(".gz") or not is_gz) else results.name + ".gz"

    def show_upload(done, total):
        if tty:
            pct = 100 * done / max(total, 1)
            bar = "#" * int(pct / 5)
            click.echo(f"\ruploading [{bar:<20}] {pct:5.1f}% of {total / 1e6:.1f} MB",
                       err=True, nl=False)

    base = server.rstrip("/")
    headers = {"Authorization": f"Bearer {token}", "User-Agent": "u6d-submit"}
    try:
        with httpx.Client(base_url=base, headers=headers, timeout=600.0) as client:
            for attempt in range(1, BUSY_ATTEMPTS + 1):
                r = client.post(
                    "/api/v1/submissions",
                    params={"split": split},  # lets the server check the quota first
                    data={"split": split, "method": method, "description": description,
                          "link": link, "public": "false" if private else "true"},
                    files={"file": (name, _Progress(body, show_upload),
                                    "application/gzip" if is_gz else "text/csv")},
                )
                if tty:
                    click.echo("", err=True)
                # 503/507: the server is overloaded or out of disk and stored nothing; the
                # same upload again is safe (an identical one is answered "already submitted")
                if r.status_code not in BUSY_STATUSES or attempt == BUSY_ATTEMPTS:
                    break
                wait_s = _retry_after_s(r)
                click.echo(f"server busy (HTTP {r.status_code}: {_detail(r)}); retrying in "
                           f"{wait_s:.0f} s (attempt {attempt + 1} of {BUSY_ATTEMPTS})",
                           err=True)
                time.sleep(wait_s)
            if r.status_code in BUSY_STATUSES:
                raise U6DError(f"the server stayed busy (HTTP {r.status_code}) through "
                               f"{BUSY_ATTEMPTS} attempts: {_detail(r)}",
                               hint="nothing was stored; run u6d-submit again later.")
            if r.status_code == 422:
                _print_rejected(r)
                sys.exit(1)
            if r.status_code >= 400:
                raise U6DError(f"the server refused the upload (HTTP {r.status_code}): "
                               f"{_detail(r)}")
            sub = r.json()
            state = "already submitted" if r.status_code == 200 else "accepted"
            click.echo(f"{state}: submission {sub['id']} ({sub['sha256'][:12]}), "
                       f"status {sub['status']}", err=True)
            if no_wait:
                click.echo(sub["url"])
                return
            sub = _wait(client, sub, timeout, poll, tty)
    except httpx.HTTPError as e:
        raise U6DError(f"cannot reach {base}: {e}", hint="check --server and the network"
                       ) from None

    if sub["status"] == "failed":
        click.echo(f"scoring failed: {sub['error']}", err=True)
        click.echo(sub["url"])
        sys.exit(1)
    s = sub["scores"]
    label = {"iadd": "IADD", "add": "ADD", "adds": "ADD-S", "acpd": "ACPD"}
    cells = "  ".join(f"{label[k]} {s[k]:.2f}" if s.get(k) is not None else f"{label[k]} —"
                      for k in label)
    rank = f", rank {sub['rank']}" if sub.get("rank") else ""
    click.echo(f"AUC (%, pooled): {cells}{rank}")
    click.echo(sub["url"])


#: Answers that mean "not stored, come back later" (overload, full disk): retried after the
#: server's Retry-After, at most BUSY_ATTEMPTS uploads in all.
BUSY_STATUSES = (503, 507)
BUSY_ATTEMPTS = 5
MAX_RETRY_AFTER_S = 120.0


def _retry_after_s(r) -> float:
    """The response's Retry-After in seconds (1-120; 5 when absent or not a number)."""
    try:
        v = float(r.headers.get("retry-after", "5"))
    except ValueError:
        v = 5.0
    return min(max(v, 1.0), MAX_RETRY_AFTER_S) if v == v else 5.0


def _detail(r) -> str:
    try:
        d = r.json().get("detail")
    except ValueError:
        return r.text[:300]
    return d if isinstance(d, str) else str(d)[:300]


def _print_rejected(r) -> None:
    try:
        doc = r.json()
    except ValueError:
        raise U6DError(f"the server rejected the file: {r.text[:300]}") from None
    click.echo(f"rejected by the server: {doc.get('detail')}", err=True)
    for e in doc.get("errors", [])[:50]:
        click.echo(f"  line {e.get('line')}: {e.get('message')}"
                   + (f" Fix: {e['fix']}" if e.get("fix") else ""), err=True)


def _wait(client, sub: dict, timeout: float, poll: float, tty: bool) -> dict:
    t0 = time.monotonic()
    i = 0
    last = None
    while sub["status"] in ("queued", "scoring"):
        if time.monotonic() - t0 > timeout:
            raise U6DError(f"still {sub['status']} after {timeout:.0f} s",
                           hint=f"look later at {sub['url']}")
        state = sub["status"] + (f" (position {sub['queue_position']})"
                                 if sub.get("queue_position") else "")
        if tty:
            click.echo(f"\r{SPINNER[i % 4]} {state} {time.monotonic() - t0:5.0f} s   ",
                       err=True, nl=False)
        elif state != last:
            click.echo(state, err=True)
        last = state
        i += 1
        time.sleep(poll)
        r = client.get(f"/api/v1/submissions/{sub['id']}")
        if r.status_code == 429 or r.status_code in BUSY_STATUSES:
            time.sleep(_retry_after_s(r))
            continue
        if r.status_code >= 400:
            raise U6DError(f"lost track of submission {sub['id']} (HTTP {r.status_code}): "
                           f"{_detail(r)}")
        sub = r.json()
    if tty:
        click.echo("\r" + " " * 40 + "\r", err=True, nl=False)
    click.echo(f"{sub['status']} in {time.monotonic() - t0:.1f} s", err=True)
    return sub


if __name__ == "__main__":
    main()
