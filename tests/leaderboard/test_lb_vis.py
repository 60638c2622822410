"""The submission page shows the evaluator's accuracy-vs-visibility chart, and the chart
route keeps the visibility rule of every other chart (private: 404 for others)."""

from __future__ import annotations

import lb_helpers
import lb_stack

lb_stack.require_stack()


def _upload(client, headers, path, **fields):
    with open(path, "rb") as f:
        return client.post("/api/v1/submissions", headers=headers,
                           data={"split": "tiny", "method": "m", **fields},
                           files={"file": (path.name, f, "text/csv")})


def _set_gt_hidden(stack, hidden: bool) -> None:
    from u6d_bench.leaderboard.storage.models import Split

    _, _, sm = stack
    with sm() as s:
        for split in s.query(Split).all():
            split.gt_hidden = hidden
        s.commit()


def test_visibility_chart_on_the_submission_page(client, make_team, run_worker, bundle,
                                                 tmp_path, stack):
    # The per-bin analysis is shown for splits whose GT is public (hidden-GT splits show
    # rounded AUCs and counts only: see test_lb_attacks).
    _set_gt_hidden(stack, False)
    ha, _ = make_team("vis-a")
    hb, _ = make_team("vis-b")
    pub = _upload(client, ha, lb_helpers.results_csv(bundle, tmp_path / "a.csv",
                                                     noise_mm=2.0)).json()
    priv = _upload(client, ha, lb_helpers.results_csv(bundle, tmp_path / "b.csv", noise_mm=5.0,
                                                      seed=3), public="false").json()
    run_worker()
    scores = client.get(f"/api/v1/submissions/{pub['id']}/scores").json()
    assert [b["range"] for b in scores["analysis"]["visibility"]["bins"]][0] == [0.0, 0.1]
    page = client.get(f"/submissions/{pub['id']}").text
    assert f'src="/submissions/{pub["id"]}/visibility.svg"' in page
    svg = client.get(f"/submissions/{pub['id']}/visibility.svg")
    assert svg.status_code == 200 and svg.headers["content-type"].startswith("image/svg+xml")
    assert b"<svg" in svg.content and b"<script" not in svg.content
    png = client.get(f"/submissions/{pub['id']}/visibility.png")
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    url = f"/submissions/{priv['id']}/visibility.svg"
    assert client.get(url, headers=hb).status_code == 404 and client.get(url).status_code == 404
    assert client.get(url, headers=ha).status_code == 200
    assert client.get(f"/submissions/{pub['id']}/visibility.gif").status_code in (404, 422)


def test_per_object_chart_metric_switch(client, make_team, run_worker, bundle, tmp_path):
    ha, _ = make_team("switch-a")
    pub = _upload(client, ha, lb_helpers.results_csv(bundle, tmp_path / "s.csv",
                                                     noise_mm=2.0)).json()
    run_worker()
    page = client.get(f"/submissions/{pub['id']}").text
    assert 'per_object.svg?metric=iadd"' in page
    assert f'href="/submissions/{pub["id"]}?chart=add"' in page
    page = client.get(f"/submissions/{pub['id']}?chart=add").text
    assert 'per_object.svg?metric=add"' in page and "<strong>ADD</strong>" in page
    assert client.get(f"/submissions/{pub['id']}?chart=<script>").status_code == 422
    svg = client.get(f"/submissions/{pub['id']}/per_object.svg?metric=add")
    assert svg.status_code == 200 and b"<svg" in svg.content
