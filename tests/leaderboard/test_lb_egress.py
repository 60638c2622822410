"""Hidden GT: one egress for numbers (issue 23, H1, H2, L1).

The attacks of the audit at 59e6042, replayed: four one-row private probes read a hidden
GT translation to 2.6e-7 mm off the bar widths of ``per_object.svg`` (H1), the CSV export
carried unrounded AUCs (H2), a refused upload's warnings told which objects an image holds
and its error the split's GT distance range (L1). Each test runs on SQLite and PostgreSQL.
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import lb_helpers
import lb_stack
import numpy as np

lb_stack.require_stack()

HEADER = "scene_id,im_id,obj_id,score,R,t,time\n"


_PATH = re.compile(rb'<path d="M ([-\d.]+) ([-\d.]+) \nL ([-\d.]+) [-\d.]+ \n'
                   rb'L [-\d.]+ [-\d.]+ \nL [-\d.]+ [-\d.]+ \nz\n" (?:clip-path="[^"]*" )?'
                   rb'style="fill: (#[0-9a-f]{6})"')


def svg_bar_aucs(svg: bytes) -> list[float]:
    """The AUCs (%) the bars of a per-object chart draw, read off their SVG coordinates:
    the axes' white background spans 0-100 %, each coloured bar starts at 0."""
    paths = _PATH.findall(svg)
    axes = next(p for p in paths if p[3] == b"#ffffff" and float(p[0]) > 0)
    x0, x100 = float(axes[0]), float(axes[2])
    return [(float(p[2]) - x0) / (x100 - x0) * 100.0 for p in paths
            if p[3] not in (b"#ffffff",) and abs(float(p[0]) - x0) < 1e-6]


def _upload(client, headers, path, *, public=True, method="m"):
    with open(path, "rb") as f:
        return client.post("/api/v1/submissions", headers=headers,
                           data={"split": "tiny", "method": method,
                                 "public": "true" if public else "false"},
                           files={"file": (path.name, f, "text/csv")})


def probe_attack(client, headers, bundle, tmp_path, read_auc, run_worker, k: int = 0):
    """Four one-row private probes around a prior 9.8 mm off GT instance ``k`` (its GT
    rotation given to the attacker: the ADD error is then the distance of the
    translations); ``read_auc(sub_id, obj_id)`` reads the probe's per-object ADD AUC off
    some output. Returns ``(recovered translation error mm, probe distances mm, the
    distances' true values mm)``."""
    key = (int(bundle.gt.scene_id[k]), int(bundle.gt.im_id[k]), int(bundle.gt.obj_id[k]))
    t_gt = bundle.gt.t_m[k] * 1000.0
    prior = t_gt + np.array([6.0, -6.0, 5.0])
    offsets = 5.0 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)
    centres = prior + offsets
    ids = []
    for j, c in enumerate(centres):
        r = _upload(client, headers, lb_helpers.probe_csv(tmp_path / f"probe{j}.csv", key,
                                                 bundle.gt.R[k], c),
                    public=False, method=f"probe{j}")
        assert r.status_code == 202, r.text
        ids.append(r.json()["id"])
    run_worker()
    n_gt = int(np.sum(bundle.gt.obj_id == key[2]))
    dist = []
    for sid in ids:
        sc = client.get(f"/api/v1/submissions/{sid}/scores", headers=headers).json()
        thr_mm = sc["per_object"][str(key[2])]["auc_threshold_m"] * 1000.0
        auc = read_auc(sid, key[2])
        dist.append(thr_mm * (1.0 - auc / 100.0 * n_gt))
    dist = np.asarray(dist)
    guess = lb_helpers.trilaterate(centres, dist)
    true = np.linalg.norm(centres - t_gt, axis=1)
    return float(np.linalg.norm(guess - t_gt)), dist, true


def test_h1_charts_of_a_hidden_split_carry_no_more_than_the_rounded_api(
        client, make_team, run_worker, bundle, tmp_path):
    """Before: the bar widths of per_object.svg gave the probes' AUCs to 1e-7 % and the
    GT translation to 2.6e-7 mm. Now the bars are drawn from the AUCs the API shows
    (rounded to 0.01 %), curves and the visibility analysis are not drawn at all."""
    h, _ = make_team("h1")

    def from_chart(sid, oid):
        svg = client.get(f"/submissions/{sid}/per_object.svg?metric=add", headers=h)
        assert svg.status_code == 200
        api = client.get(f"/api/v1/submissions/{sid}/scores", headers=h).json()
        rounded = api["metrics"]["ADD"]["per_object"][str(oid)]["auc"]
        bars = svg_bar_aucs(svg.content)
        # object 1's bar first (ids sorted); it carries the rounded AUC, nothing finer
        assert abs(bars[0] - rounded) < 1e-4, (bars, rounded)
        return bars[0]

    err, dist, true = probe_attack(client, h, bundle, tmp_path, from_chart, run_worker)
    # the rounding to 0.01 % of an AUC over 4 GT instances quantises each distance to
    # threshold x 4e-4 (about 0.02 mm): the chart gives the attacker exactly that
    assert np.all(np.abs(dist - true) < 0.011), (dist, true)
    assert err > 1e-3, f"the GT translation recovered to {err:.2g} mm from the chart"
    sid = client.get("/api/v1/submissions", headers=h).json()[0]["id"]
    for chart in ("curves", "visibility"):
        for fmt in ("svg", "png"):
            r = client.get(f"/submissions/{sid}/{chart}.{fmt}", headers=h)
            assert r.status_code == 404, (chart, fmt, r.status_code)
            assert "hidden" in r.json()["detail"]
    r = client.get(f"/compare/curves.svg?a={sid}&b={sid}", headers=h)
    assert r.status_code == 404
    page = client.get(f"/submissions/{sid}", headers=h).text
    assert "curves.svg" not in page and "visibility.svg" not in page


def test_h2_csv_export_of_a_hidden_split_is_rounded(client, make_team, run_worker, bundle,
                                                    tmp_path):
    """Before: leaderboard.csv exported the full-precision AUCs (one public probe gave its
    error to 8e-11 mm), with no token."""
    h, _ = make_team("h2")
    for j, noise in enumerate((1.234567, 3.3)):
        r = _upload(client, h, lb_helpers.results_csv(bundle, tmp_path / f"c{j}.csv",
                                                      noise_mm=noise, seed=j),
                    method=f"c{j}")
        assert r.status_code == 202
    run_worker()
    text = client.get("/splits/tiny/leaderboard.csv").text
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 2
    api = {e["id"]: e["scores"] for e in
           client.get("/api/v1/splits/tiny/leaderboard").json()["entries"]}
    for row in rows:
        for col in ("iadd_auc", "add_auc", "adds_auc", "acpd_auc"):
            if row[col] == "":
                continue
            assert re.fullmatch(r"-?\d+(\.\d{1,2})?", row[col]), (col, row[col])
            assert float(row[col]) == api[int(row["id"])][col[:-4]]


# ------------------------------------------------ every route, on a hidden split
#: routes that send no number derived from a split's GT, and why (the walk skips them)
NO_NUMBERS = {
    ("GET", "/healthz"): "liveness and the server's clock",
    ("GET", "/openapi.json"): "the API's schema, the same for every deployment",
    ("GET", "/static"): "the package's stylesheet",
    ("GET", "/login"): "the login form",
    ("POST", "/login"): "sets the session cookie and redirects",
    ("POST", "/logout"): "ends the session and redirects",
    ("POST", "/submissions/{sub_id}/visibility"): "changes a flag and redirects",
    ("POST", "/submissions/{sub_id}/delete"): "deletes and redirects",
    ("DELETE", "/api/v1/submissions/{sub_id}"): "204 without a body",
}
#: routes whose every request answers 404 on a hidden split (nothing drawn)
NOT_ON_HIDDEN = {"/submissions/{sub_id}/curves.{fmt}", "/submissions/{sub_id}/visibility.{fmt}",
                 "/compare/curves.{fmt}", "/submissions/{sub_id}/worst/{k}.png"}
#: optional query parameters tried one at a time (svg only for charts)
VARIANTS = {"sort": ("iadd", "add", "iadd_mean", "date", "method"), "order": ("asc",),
            "all": (1,), "metric": ("add", "adds", "acpd"), "chart": ("add", "acpd"),
            "team": ("walk-a",)}
#: figures shown rounded to 0.01 (%), and the BOP fractions shown rounded to 1e-4
FINE = {"auc_pooled", "auc_mean_per_object", "auc", "estimate", "low", "high"}
BOP_FIELDS = ("bop19_average_recall", "bop24_mAP")
#: floats sent as they are: the file's own runtime, object geometry, evaluator settings
AS_IS = {"mean_time_per_image_s", "diameter_m", "box_diagonal_m", "auc_threshold_m",
         "level", "max_threshold"}
AS_IS_BLOCKS = {"options", "results", "bundle", "format", "format_version",
                "package_version"}
COLUMN_NAMES = ("iadd_auc", "add_auc", "adds_auc", "acpd_auc", "bop19_ar", "bop24_ap")
GT_WARNINGS = [
    {"line": 2, "column": "obj_id", "value": "[1 0 2]", "severity": "warning",
     "message": "object 2 is not in image (scene 1, image 0) of this split: the estimate "
     "will count as extra", "fix": "estimate only the objects listed",
     "kind": "object_not_in_image"},
    {"line": 2, "column": "R", "value": "", "severity": "warning",
     "message": "3 of 4 rows with a GT instance near their t fit it with R transposed "
     "(median rotation error 0.4 deg) and not as written (37 deg); 1 fit as written: the "
     "rotations look transposed (column-major)", "fix": "transpose R",
     "kind": "rotation_transposed"}]


def perturb(obj, bump: int, key: str | None = None):
    """A scores dict whose shown figures keep their rounding (``bump`` 1 or 4 thousandths
    above the rounded value) and whose never-shown numbers all move."""
    if isinstance(obj, dict):
        return {k: (v if k in AS_IS_BLOCKS else perturb(v, bump, k)) for k, v in obj.items()}
    if isinstance(obj, list):
        return [perturb(v, bump, key) for v in obj]
    if isinstance(obj, bool) or not isinstance(obj, float):
        return obj
    if key in FINE:
        return round(obj, 2) + bump * 1e-3
    if key and key.startswith(BOP_FIELDS):
        return round(obj, 4) + bump * 1e-5
    if key in AS_IS:
        return obj
    return obj * (1.0 + 0.1 * bump) + 0.01 * bump


def _set_state(stack, ids, bump: int, originals) -> None:
    """Store the perturbed numbers in every submission, as a worker would have, and
    recompute the split's stored ranking."""
    import json

    from u6d_bench.leaderboard.storage.models import Submission

    try:  # the stored ranking (before it, at 59e6042, views ranked the live rows)
        from u6d_bench.leaderboard import board
    except ImportError:
        board = None

    with stack[2]() as s:
        for sid in ids:
            sub = s.get(Submission, sid)
            o = originals[sid]
            sub.scores_json = json.dumps(perturb(o["scores"], bump))
            sub.curves_json = json.dumps(perturb(o["curves"], bump))
            for c in COLUMN_NAMES:
                v = o[c]
                setattr(sub, c, None if v is None else round(v, 2) + bump * 1e-3)
            sub.description = ""  # the walk's PATCH sets it: the same in both passes
            # GT-derived warnings stored by an older version: never shown
            sub.warnings_json = json.dumps(GT_WARNINGS if bump == 4 else [])
        if board is not None:
            board.recompute_session(s, sub.split_id)
        s.commit()
    stack[0].state.chart_cache.clear()


def _params(path: str) -> list[str]:
    return re.findall(r"{(\w+)(?::\w+)?}", path)


def _query_params(dependant) -> list:
    """The query parameters of a route and of all its dependencies."""
    out = list(dependant.query_params)
    for d in dependant.dependencies:
        out += _query_params(d)
    return out


def _requests(app, ids, fmt_ids):
    """Every request the walk makes: ``[(method, path, url, kwargs-maker name)]``; fails
    on a route it cannot exercise."""
    from fastapi.routing import APIRoute
    from starlette.routing import Mount

    fill = {"sub_id": ids, "split": ["tiny"], "fmt": ["svg", "png"], "k": [0]}
    query_fill = {"a": ids[:1], "b": ids[1:2]}
    out, seen, missing = [], set(), []
    for path, route in lb_helpers.app_routes(app):
        methods = sorted(({"GET"} if isinstance(route, Mount)
                          else set(getattr(route, "methods", ()) or ())) - {"HEAD"})
        for method in methods:
            key = (method, path)
            seen.add(key)
            if key in NO_NUMBERS:
                continue
            names = _params(path)
            if any(n not in fill for n in names) or isinstance(route, Mount):
                missing.append(f"{method} {path}: cannot fill {names}")
                continue
            required, optional = [], []
            if isinstance(route, APIRoute):
                for q in _query_params(route.dependant):
                    (required if q.field_info.is_required() else optional).append(q.alias)
            if any(q not in query_fill for q in required):
                missing.append(f"{method} {path}: cannot fill the query {required}")
                continue
            if method != "GET" and key not in EXERCISE:
                missing.append(f"{method} {path}: not in EXERCISE nor NO_NUMBERS")
                continue
            combos = [{}]
            for n in names:
                combos = [{**c, n: v} for c in combos for v in fill[n]]
            for c in combos:
                url = path
                for n, v in c.items():
                    url = re.sub(r"{" + n + r"(?::\w+)?}", str(v), url)
                query = {q: query_fill[q][0] for q in required}
                out.append((method, path, url, query))
                if c.get("fmt", "svg") == "svg" and method == "GET":
                    for q in optional:
                        for v in VARIANTS.get(q, ()):
                            out.append((method, path, url, {**query, q: v}))
    stale = [k for k in NO_NUMBERS if k not in seen]
    assert not missing, "routes the walk cannot exercise:\n" + "\n".join(missing)
    assert not stale, f"NO_NUMBERS lists routes that do not exist: {stale}"
    return out


def _refused_csv(bundle) -> bytes:
    """A file the server refuses (a NaN translation on line 3), with rows for every
    image and object: its warnings must tell nothing about the GT."""
    lines = [HEADER.strip()]
    for s_ in (1, 2):
        for i in (0, 1):
            for o in (1, 2):
                lines.append(f"{s_},{i},{o},0.9,1 0 0 0 1 0 0 0 1,10 20 700,0.1")
    lines[2] = "1,0,2,0.9,1 0 0 0 1 0 0 0 1,nan 20 700,0.1"
    return ("\n".join(lines) + "\n").encode()


def _exercise_upload(client, headers, bundle, _url):
    return client.post("/api/v1/submissions", headers=headers,
                       data={"split": "tiny", "method": "walk", "public": "false"},
                       files={"file": ("r.csv", _refused_csv(bundle), "text/csv")})


def _exercise_submit(client, headers, bundle, _url):
    page = client.get("/submit", headers=headers)
    m = re.search(r'name="csrf" value="([^"]+)"', page.text)
    return client.post("/submit", headers=headers,
                       data={"split": "tiny", "method": "walk", "private": "1",
                             "csrf": m.group(1) if m else ""},
                       files={"file": ("r.csv", _refused_csv(bundle), "text/csv")})


def _exercise_patch(client, headers, bundle, url):
    return client.patch(url, headers=headers, json={"description": "walk"})


#: how the walk sends the routes that are not GET
EXERCISE = {("POST", "/api/v1/submissions"): _exercise_upload,
            ("POST", "/submit"): _exercise_submit,
            ("PATCH", "/api/v1/submissions/{sub_id}"): _exercise_patch}

#: what the findings computed from a split's GT say (which objects an image holds, the
#: GT distance range): never in a hidden split's responses
GT_FACTS = (b"is not in image", b"object_not_in_image", b"not a scored GT instance",
            b"object_not_target", b"GT distances are")
_DECIMALS = re.compile(r"\d+\.(\d+)")
_ROUNDED_KEYS = {"iadd", "add", "adds", "acpd", "bop19", "bop24", "auc", "auc_pooled",
                 "auc_mean_per_object", "estimate", "low", "high", "ci", "a", "b", "diff"}


def _json_too_fine(obj, key=None, path="") -> list[str]:
    """The figures of a JSON body finer than the documented precision (0.01 %; BOP
    fractions 1e-4)."""
    out = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _json_too_fine(v, k, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += _json_too_fine(v, key, f"{path}[{i}]")
    elif isinstance(obj, float):
        places = 4 if key and str(key).startswith(BOP_FIELDS) else 2
        if (key in _ROUNDED_KEYS or places == 4) and abs(obj - round(obj, places)) > 1e-9:
            out.append(f"{path}={obj!r}")
    return out


_SVG_ID = re.compile(rb"\b[mp][0-9a-f]{10}\b")


def _normalised(body: bytes, ctype: str) -> bytes:
    """The body without what differs between two drawings of one chart: matplotlib names
    an SVG clip path or marker after a hash with a random salt (``url(#p1bde9bda6d)``)."""
    return _SVG_ID.sub(b"svg-id", body) if "svg" in ctype else body


def _first_difference(a: bytes, b: bytes) -> str:
    """Where two bodies first differ, with 40 bytes of context (for the message)."""
    i = next((j for j, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
    return f"byte {i}: {a[max(0, i - 40):i + 40]!r} vs {b[max(0, i - 40):i + 40]!r}"


def test_every_route_sends_a_hidden_split_only_coarsened_numbers(
        stack, make_team, run_worker, bundle, tmp_path):
    """Walk the app's route table (app.routes: a new route is walked without editing this
    test) as anonymous, as the submitting team and as another team, web session and API
    token, on a hidden split, twice: once with every stored figure 1/1000 above its
    rounding and every never-shown number (errors, curves, analysis bins and counts per
    bin, an old GT-derived warning) as scored, once with the figures 4/1000 above and the
    never-shown numbers all moved. A response that differs between the two depends on
    something finer than the documented precision or on a GT fact that must not leave;
    JSON figures must also be written rounded."""
    import json

    from fastapi.testclient import TestClient

    from u6d_bench.leaderboard import security
    from u6d_bench.leaderboard.storage.models import Submission

    app = stack[0]
    app.state.limiter = security.RateLimiter(10**6, 10**6)
    app.state.anon_limiter = security.RateLimiter(10**6, 10**6)
    clients = {}
    for name in ("anonymous", "owner", "other"):
        c = TestClient(app)
        c.__enter__()
        clients[name] = [c, {}]
    try:
        for name, team in (("owner", "walk-a"), ("other", "walk-b")):
            h, token = make_team(team)
            c = clients[name][0]
            page = c.get("/login")
            csrf = re.search(r'name="csrf" value="([^"]+)"', page.text).group(1)
            assert c.post("/login", data={"token": token, "csrf": csrf},
                          follow_redirects=False).status_code == 303
            clients[name][1] = h
        owner = clients["owner"]
        ids = []
        for j, (public, noise) in enumerate(((True, 2.0), (False, 7.0))):
            r = _upload(owner[0], owner[1], lb_helpers.results_csv(
                bundle, tmp_path / f"w{j}.csv", noise_mm=noise, seed=j), public=public,
                method=f"walk{j}")
            assert r.status_code == 202, r.text
            ids.append(r.json()["id"])
        assert run_worker() == 2
        originals = {}
        with stack[2]() as s:
            for sid in ids:
                sub = s.get(Submission, sid)
                originals[sid] = {"scores": json.loads(sub.scores_json),
                                  "curves": json.loads(sub.curves_json),
                                  **{c: getattr(sub, c) for c in COLUMN_NAMES}}
        assert originals[ids[0]]["scores"].get("analysis"), "the scores have no analysis"
        requests = _requests(app, ids, ids)
        got: dict[int, dict] = {}
        for bump in (1, 4):
            _set_state(stack, ids, bump, originals)
            got[bump] = {}
            for viewer, (c, h) in clients.items():
                for i, (method, path, url, query) in enumerate(requests):
                    if method == "GET":
                        r = c.get(url, params=query, headers=h)
                    else:
                        r = EXERCISE[(method, path)](c, h, bundle, url)
                    ctype = r.headers.get("content-type", "")
                    got[bump][(viewer, i)] = (r.status_code, _normalised(r.content, ctype),
                                              ctype)
        differ, fine, failed, ok_routes = [], [], [], set()
        for (viewer, i), (status, body, ctype) in got[1].items():
            method, path, url, query = requests[i]
            where = f"{viewer} {method} {url} {query}"
            if status >= 500 or status == 429:
                failed.append(f"{where}: {status}")
            if status < 300:
                ok_routes.add(path)
            if got[4][(viewer, i)][:2] != (status, body):
                differ.append(f"{where}: {_first_difference(body, got[4][(viewer, i)][1])}")
            fine += [f"{where}: says {m!r}" for m in GT_FACTS if m in body]
            if "json" in ctype:
                try:
                    doc = json.loads(body)
                except ValueError:
                    doc = None
                fine += [f"{where}: {x}" for x in _json_too_fine(doc)]
            if status == 404 and path in NOT_ON_HIDDEN and b"hidden" not in body \
                    and b"no submission" not in body:
                failed.append(f"{where}: 404 without saying why")
        assert not differ, ("responses that depend on numbers below the precision or on "
                            "GT facts:\n" + "\n".join(differ))
        assert not fine, "figures finer than 0.01 %:\n" + "\n".join(fine)
        assert not failed, "\n".join(failed)
        # every walked route answered something at least once (not all refusals)
        walked = {p for _, p, _, _ in requests}
        assert walked - ok_routes <= NOT_ON_HIDDEN | {"/api/v1/submissions", "/submit"}, \
            walked - ok_routes
        assert ok_routes & NOT_ON_HIDDEN == set(), ok_routes & NOT_ON_HIDDEN
    finally:
        for c, _ in clients.values():
            c.__exit__(None, None, None)


def _holes_split(stack, tmp_path, *, hidden: bool) -> None:
    """Register split ``holes``: the tiny scene with object 2 absent from (scene 1,
    image 0), so a file estimating it there gets the "not in image" finding."""
    from u6d_bench.leaderboard.storage import repository as repo

    path = lb_helpers.make_bundle(tmp_path / "holes.u6d", split="holes", seed=3,
                                  absent=((1, 0, 2),))
    with stack[2]() as s:
        sp = repo.add_split(s, stack[0].state.settings.bundle_dir, path)
        sp.gt_hidden, sp.quota_per_day = hidden, 10**6
        s.commit()


def _post(client, headers, split: str, name: str, data: bytes):
    return client.post("/api/v1/submissions", headers=headers,
                       data={"split": split, "method": "l1", "public": "false"},
                       files={"file": (name, data, "text/csv")})


def _quota_used(stack, team: str, split: str) -> int:
    from sqlalchemy import select

    from u6d_bench.leaderboard.storage import repository as repo
    from u6d_bench.leaderboard.storage.models import Split

    with stack[2]() as s:
        sp = s.scalar(select(Split).where(Split.name == split))
        return repo.quota_used(s, repo.get_team(s, team).id, sp.id, 0.0)


def _rows_csv(rows: list[tuple], t_scale: float = 1.0) -> bytes:
    """A result file of ``(scene, im, obj, t_mm)`` rows (identity rotations)."""
    lines = [HEADER.strip()]
    for s_, i, o, t in rows:
        lines.append(f"{s_},{i},{o},0.9,1 0 0 0 1 0 0 0 1,"
                     f"{' '.join(f'{v * t_scale:.6f}' for v in t)},0.1")
    return ("\n".join(lines) + "\n").encode()


def test_l1_a_refused_upload_tells_no_gt_fact(client, make_team, stack, bundle, tmp_path):
    """Before: a refused upload spent no quota, yet its warnings were computed against the
    hidden GT ("object 2 is not in image (scene 1, image 0)": which objects each image
    holds) and a file in cm was told "the split's GT distances are 0.52-0.89 m" (free
    bisection of the GT range). Now the checks of a hidden split run without its GT; the
    one that needs it (the unit check) spends one quota unit when it refuses, and its
    message names the unit, not the GT range."""
    _holes_split(stack, tmp_path, hidden=True)
    make_team("l1")
    h = make_team("l1b")[0]
    keys = [(s_, i, o) for s_ in (1, 2) for i in (0, 1) for o in (1, 2)]
    # refused by a NaN (the last line), with a row of object 2 in (1, 0), where it is not
    refused = _rows_csv([(*k, (10.0, 20.0, 700.0)) for k in keys]).replace(
        b"2,1,2,0.9,1 0 0 0 1 0 0 0 1,10.000000", b"2,1,2,0.9,1 0 0 0 1 0 0 0 1,nan", 1)
    r = _post(client, h, "holes", "refused.csv", refused)
    assert r.status_code == 422, r.text
    assert "nan" in r.text.lower() or "finite" in r.text.lower(), r.text
    assert "not in image" not in r.text and "object_not_in_image" not in r.text, r.text
    assert _quota_used(stack, "l1b", "holes") == 0  # a refusal by the GT-free checks
    # accepted with that row: no GT-derived warning is stored or shown either
    ok = _rows_csv([(*k, (10.0, 20.0, 700.0)) for k in keys])
    r = _post(client, h, "holes", "ok.csv", ok)
    assert r.status_code == 202, r.text
    assert "not in image" not in client.get(f"/api/v1/submissions/{r.json()['id']}",
                                            headers=h).text
    # a file in cm: refused by the unit check, which read the GT: it costs a unit
    cm = _rows_csv([(*k, (10.0, 20.0, 700.0)) for k in keys], t_scale=0.1)
    r = _post(client, h, "holes", "cm.csv", cm)
    assert r.status_code == 422, r.text
    assert "centimetres" in r.text and "multiply t by 10" in r.text, r.text
    assert "GT distances are" not in r.text and " m;" not in r.text, r.text
    assert "quota" in r.text, r.text
    assert _quota_used(stack, "l1b", "holes") == 2  # the accepted file and the refusal
    # the checks themselves still work where the GT is public (the test can fail)
    with stack[2]() as s:
        from sqlalchemy import update

        from u6d_bench.leaderboard.storage.models import Split

        s.execute(update(Split).where(Split.name == "holes").values(gt_hidden=False))
        s.commit()
    r = _post(client, make_team("l1c")[0], "holes", "refused.csv", refused)
    assert r.status_code == 422 and "not in image" in r.text, r.text
    r = _post(client, make_team("l1d")[0], "holes", "cm.csv", cm)
    assert r.status_code == 422 and "GT distances are" in r.text, r.text
    assert _quota_used(stack, "l1d", "holes") == 0


#: the stored columns of a submission that derive from the split's GT
STORED_NUMBERS = frozenset({"scores_json", "curves_json", "replicates_json", "warnings_json",
                            "iadd_auc", "add_auc", "adds_auc", "acpd_auc", "bop19_ar",
                            "bop24_ap"})


def test_the_web_layer_reads_stored_numbers_only_through_the_egress():
    """The route walk sees the routes there are; this sees the code: no module of the web
    layer nor template reads a submission's stored scores, curves, warnings or headline
    columns itself (``leaderboard/egress.py`` does, and ``board.py`` for the stored
    ranking). At 59e6042 ``web/views.py`` and ``web/routes/pages.py`` read ``iadd_auc``
    and ``scores_json`` directly."""
    import ast

    import u6d_bench.leaderboard as lb

    root = Path(lb.__file__).parent
    found = []
    for py in sorted((root / "web").rglob("*.py")):
        for node in ast.walk(ast.parse(py.read_text(), str(py))):
            if isinstance(node, ast.Attribute) and node.attr in STORED_NUMBERS:
                found.append(f"{py.relative_to(root)}:{node.lineno}: .{node.attr}")
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "getattr" \
                    and len(node.args) > 1 and isinstance(node.args[1], ast.Constant) \
                    and node.args[1].value in STORED_NUMBERS:
                found.append(f"{py.relative_to(root)}:{node.lineno}: getattr {node.args[1].value}")
    pattern = re.compile(r"\.(" + "|".join(sorted(STORED_NUMBERS)) + r")\b")
    for html in sorted((root / "templates").rglob("*.html")):
        for n, line in enumerate(html.read_text().splitlines(), 1):
            if pattern.search(line):
                found.append(f"{html.relative_to(root)}:{n}: {line.strip()[:80]}")
    assert (root / "web" / "views.py").exists() and (root / "templates").is_dir()
    assert not found, "stored numbers read without leaderboard/egress.py:\n" + "\n".join(found)
