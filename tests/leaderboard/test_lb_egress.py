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


def _probe_csv(path: Path, key, R, t_mm) -> Path:
    s_, i_, o_ = key
    r = " ".join(f"{v:.12f}" for v in np.asarray(R).reshape(-1))
    path.write_text(HEADER + f"{s_},{i_},{o_},0.9,{r},{' '.join(f'{v:.6f}' for v in t_mm)},"
                    "0.1\n")
    return path


def _trilaterate(centres: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """The point at distances ``dist`` from 4 ``centres`` (linear least squares)."""
    a = 2 * (centres[1:] - centres[0])
    b = (dist[0] ** 2 - dist[1:] ** 2 + (centres[1:] ** 2).sum(1)
         - (centres[0] ** 2).sum())
    return np.linalg.lstsq(a, b, rcond=None)[0]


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
        r = _upload(client, headers, _probe_csv(tmp_path / f"probe{j}.csv", key,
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
    guess = _trilaterate(centres, dist)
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
