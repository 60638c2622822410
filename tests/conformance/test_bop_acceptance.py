"""Every result file the toolkit's scripts score is scored by the BOP modes, with its figures.

One LM-O-like tree (``trees.py``), one bundle, and a set of result files written the way
users write them: all frames of a scene (CNOS-style), objects outside the dataset, exact
duplicates, NaN/inf scores and translations, placeholder rotations (all-zero, reflected,
badly scaled), negative times, -1 mixed with real times, an extra header name, scores
of -1, unsorted / sorted / reshuffled rows, t in metres, a header-only file. The
toolkit's own ``eval_bop19_pose.py`` and ``eval_bop24_pose.py`` run once on all of them
(one invocation each, every file in ``--result_filenames``), and
``inout.check_bop_results`` (``check_results_bop19.py``'s check) once on every file;
u6d-eval's figures must equal the toolkit's, and u6d-validate's BOP mode must warn about
exactly the files the toolkit's check rejects.
"""

from __future__ import annotations

import gzip
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from u6d_bench.datasets.base import open_dataset
from u6d_bench.datasets.build import build_bundle
from u6d_bench.evaluation import score_results
from u6d_bench.results import InvalidResultFile, validate_file
from u6d_bench.results.toolkit_rules import KIND as REJECTS

from .bop_pipeline import run_script, toolkit_copy
from .trees import estimates, lmo_like_tree

DATASET = "u6dlmo"
BOP19_KEYS = ("bop19_average_recall_mssd", "bop19_average_recall_mspd")
BOP24_KEYS = ("bop24_mAP_mssd", "bop24_mAP_mssd_mm", "bop24_mAP_mspd", "bop24_mAP",
              "bop25_mAP", "bop25_mAP_mm")
HEADER = "scene_id,im_id,obj_id,score,R,t,time"

_CHECK = """
import glob, os
from bop_toolkit_lib import inout
names, passed = [], []
for path in sorted(glob.glob(os.path.join(inp["folder"], "*"))):
    ok, msg = inout.check_bop_results(path, version="bop19")
    names.append(os.path.basename(path))
    passed.append(bool(ok))
out["names"] = np.array(names)
out["passed"] = np.array(passed)
"""


def _row(s, im, o, score, R, t, time):
    f = lambda v: " ".join(repr(float(x)) for x in np.ravel(v))  # noqa: E731
    return f"{s},{im},{o},{score},{f(R)},{f(t)},{time}"


def _gt_rows(root: Path):
    """(scene, image, obj, R, t) of every GT instance, scene_gt.json order."""
    out = []
    for folder in sorted((root / "test").iterdir()):
        gt = json.loads((folder / "scene_gt.json").read_text())
        for im in sorted(gt, key=int):
            for g in gt[im]:
                out.append((int(folder.name), int(im), g["obj_id"],
                            np.asarray(g["cam_R_m2c"], float).reshape(3, 3),
                            np.asarray(g["cam_t_m2c"], float)))
    return out


def _set_score(line: str, score: str) -> str:
    f = line.split(",")
    f[3] = score
    return ",".join(f)


def _nan_scores(body: list[str], gts, first_time) -> list[str]:
    """NaN scores first in the file, in the middle, tied with real scores, several per
    image and per object (targets of several instances too), and in the image over
    BOP24's cap of 100 (the base's image (2, 0))."""
    rows = [_set_score(r, "nan") if k == 0 or k % 9 == 4 or k % 13 == 7 else r
            for k, r in enumerate(body)]
    # near-GT estimates with a NaN score: they match if the sort ranks them first
    near = [_row(s, im, o, "nan", R, t + 1.0, first_time[(str(s), str(im))])
            for s, im, o, R, t in gts[:24:3]]
    far = [_row(s, im, o, "nan", R, t + 40.0, first_time[(str(s), str(im))])
           for s, im, o, R, t in gts[1:24:4]]
    # ties with real scores next to NaN ones
    tie = [_row(s, im, o, "0.5", R, t + 3.0, first_time[(str(s), str(im))])
           for s, im, o, R, t in gts[:24:3]]
    cap = [_row(2, 0, o, ("nan", "0.3", "nan", "0.9")[k % 4], R, t + k + 0.25,
                first_time[("2", "0")])
           for k, (s, im, o, R, t) in enumerate(g for g in gts if g[:2] == (2, 0))]
    return near[:4] + rows[:40] + tie + cap + rows[40:] + far + near[4:]


def _cases(root: Path, base: list[str]) -> tuple[dict[str, str], dict[str, str]]:
    """(files the toolkit scores, files its check rejects): name -> text."""
    rng = np.random.default_rng(7)
    body = base[1:]
    gts = _gt_rows(root)
    first_time = {}
    for line in body:
        s, im = line.split(",")[:2]
        first_time.setdefault((s, im), line.rsplit(",", 1)[1])

    def text(rows, header=HEADER):
        return "\n".join([header, *rows]) + "\n"

    scored: dict[str, str] = {"base": text(body)}
    # CNOS-style: every frame of each scene, most of them not targets; and a scene that
    # is not in the split at all
    frames = [_row(s, im, o, 0.8, R, t + 3.0, 0.4) for s, _, o, R, t in gts[:3]
              for im in range(4, 40)]
    frames += [_row(9, im, 1, 0.9, np.eye(3), [0, 0, 700], 0.4) for im in range(5)]
    scored["allframes"] = text(body + frames)
    # objects outside the dataset, some with top scores in the image BOP24 caps
    extra = [_row(2, 0, 99, 0.95, np.eye(3), [k, 0, 800], first_time[("2", "0")])
             for k in range(100)]
    extra += [_row(s, im, 7, 0.6, R, t, first_time[(str(s), str(im))])
              for s, im, _, R, t in gts[::4]]
    scored["extraobj"] = text(body[:50] + extra + body[50:])
    # exact duplicate rows, each right after its original
    dup = list(body)
    for k in sorted(rng.choice(len(body), 12, replace=False))[::-1]:
        dup.insert(int(k) + 1, body[int(k)])
    scored["dup"] = text(dup)
    # NaN / inf scores and translations (placeholders for failed detections)
    nf = []
    for k, (s, im, o, R, t) in enumerate(gts[:8]):
        tm = first_time[(str(s), str(im))]
        score = ("0.2", "inf", "-inf", "0.99")[k % 4]
        tt = np.array(t) + 2.0
        if k % 2:
            tt = np.array([np.nan, 0, 0]) if k % 4 == 1 else np.array([np.inf, 0, 1])
        nf.append(_row(s, im, o, score, R, tt, tm))
    scored["nonfinite"] = text(body + nf)
    scored["nanscore"] = text(_nan_scores(body, gts, first_time))
    # placeholder rotations: all-zero, reflected, badly scaled (2x and 1.02x)
    br = []
    for k, (s, im, o, R, t) in enumerate(gts[1:13]):
        tm = first_time[(str(s), str(im))]
        Rb = (np.zeros((3, 3)), -R, 2.0 * R, 1.02 * R)[k % 4]
        br.append(_row(s, im, o, 0.97, Rb, t, tm))
    scored["badrot"] = text(br + body)
    # time -2 for a whole image; -1 mixed with real times in another
    tms = []
    for line in body:
        s, im = line.split(",")[:2]
        head, tm = line.rsplit(",", 1)
        if (s, im) == ("2", "1"):
            tm = "-2"
        elif (s, im) == ("3", "0") and rng.uniform() < 0.5:
            tm = "-1"
        tms.append(f"{head},{tm}")
    scored["times"] = text(tms)
    scored["header"] = text(body, header=HEADER + ",comment")
    # scores of -1 and time -1 everywhere
    neg = []
    for k, line in enumerate(body):
        f = line.split(",")
        f[3] = "-1" if k % 3 == 0 else f[3]
        f[6] = "-1"
        neg.append(",".join(f))
    scored["negscore"] = text(neg)
    order = rng.permutation(len(body))
    scored["shuffled"] = text([body[i] for i in order])
    scored["sorted"] = text(sorted(body, key=lambda r: (
        int(r.split(",")[0]), int(r.split(",")[1]), int(r.split(",")[2]),
        -float(r.split(",")[3]))))
    metres = []
    for line in body:
        f = line.split(",")
        f[5] = " ".join(repr(float(x) / 1000.0) for x in f[5].split())
        metres.append(",".join(f))
    scored["metres"] = text(metres)
    scored["empty"] = HEADER + "\n"

    rejected: dict[str, str] = {}
    cols = HEADER.split(",")
    swap = [1, 0, 2, 3, 4, 5, 6]
    rejected["reordered"] = text([",".join(line.split(",")[i] for i in swap)
                                  for line in body], header=",".join(cols[i] for i in swap))
    rejected["blank"] = text(body) + "\n"
    rejected["floatids"] = text([line.replace(",", ".0,", 1) for line in body])
    rejected["expids"] = text([",".join([f.split(",")[0], f"{f.split(',')[1]}e0",
                                         *f.split(",")[2:]]) for f in body])
    rejected["spaced"] = text(body, header=", ".join(cols))
    td = list(body)
    s0, im0 = td[0].split(",")[:2]
    k = next(i for i, r in enumerate(td[1:], 1) if r.split(",")[:2] == [s0, im0])
    td[k] = td[k].rsplit(",", 1)[0] + ",9.5"
    rejected["timediff"] = text(td)
    return scored, rejected


@pytest.fixture(scope="module")
def acc(bop_toolkit, tmp_path_factory):
    return run_cases(bop_toolkit, tmp_path_factory.mktemp("bop-acc"))


def run_cases(bop_toolkit, tmp: Path) -> dict:
    """Write the tree, bundle and files under ``tmp``; run the toolkit on them."""
    bop_path, results, eval_path, rej = (tmp / d for d in ("bop", "results", "eval", "rej"))
    for d in (bop_path, results, eval_path, rej):
        d.mkdir()
    facts = {DATASET: lmo_like_tree(bop_path / DATASET)}
    copy = toolkit_copy(bop_toolkit.dir, tmp, facts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        bundle = build_bundle(open_dataset("bop", bop_path / DATASET), tmp / "b.u6d")
    scored, rejected = _cases(bop_path / DATASET, estimates(bop_path / DATASET))
    paths = {}
    for name, txt in scored.items():
        paths[name] = results / f"{name}_{DATASET}-test.csv"
        paths[name].write_text(txt)
    for name, txt in rejected.items():
        paths[name] = rej / f"{name}_{DATASET}-test.csv"
        paths[name].write_text(txt)
    paths["gzip"] = rej / f"gzip_{DATASET}-test.csv.gz"
    paths["gzip"].write_bytes(gzip.compress(scored["base"].encode()))
    # one toolkit run per script over every scored file
    names = ",".join(p.name for n, p in paths.items() if n in scored)
    tk = {}
    for script, targets, final in (
            ("eval_bop19_pose.py", "test_targets_bop19.json", "scores_bop19.json"),
            ("eval_bop24_pose.py", "test_targets_bop24.json", "scores_bop24.json")):
        run_script(bop_toolkit, copy, script, bop_path=bop_path, results_path=results,
                   eval_path=eval_path, result=names, targets=targets)
        for n in scored:
            tk.setdefault(n, {}).update(json.loads(
                (eval_path / paths[n].name.split(".")[0] / final).read_text()))
    checks = {}
    for folder in (results, rej):
        got = bop_toolkit.call(_CHECK, folder=str(folder))
        checks.update({str(a): bool(b) for a, b in zip(got["names"], got["passed"])})
    return dict(bundle=bundle, paths=paths, tk=tk, checks=checks, scored=scored,
                rejected=[*rejected, "gzip"])


def _ours(acc, name, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return score_results(acc["paths"][name], acc["bundle"], metrics=["ADD"], bop19=True,
                             bop24=True, vsd=False, **kw)


def _same(a, b):
    return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-12


SCORED = ["base", "allframes", "extraobj", "dup", "nonfinite", "nanscore", "badrot", "times",
          "header", "negscore", "shuffled", "sorted", "empty"]


@pytest.mark.parametrize("name", SCORED)
def test_scored_with_the_toolkits_figures(acc, name):
    ours, tk = _ours(acc, name), acc["tk"][name]
    for key in BOP19_KEYS:
        assert _same(ours["bop19"][key], tk[key]), (name, key, ours["bop19"][key], tk[key])
    for key in BOP24_KEYS:
        assert _same(ours["bop24"][key], tk[key]), (name, key, ours["bop24"][key], tk[key])
    for p in ("bop19", "bop24"):
        t_ours, t_tk = ours[p][f"{p}_average_time_per_image"], tk[f"{p}_average_time_per_image"]
        if name == "empty":  # documented: the toolkit's np.mean([]) is NaN, ours -1.0
            assert t_ours == -1.0 and math.isnan(t_tk)
        else:
            assert _same(t_ours, t_tk), (name, p, t_ours, t_tk)
    if name not in ("empty", "negscore"):
        assert 0 < tk["bop19_average_recall_mssd"] < 1, name  # not a trivial case


def test_metres_refused_naming_the_flag_then_scored_as_the_toolkit(acc):
    with pytest.raises(InvalidResultFile) as e:
        _ours(acc, "metres", units_ok=False)
    assert e.value.reason == "units"
    assert "--units-ok" in e.value.report.warnings[0].fix
    ours, tk = _ours(acc, "metres", units_ok=True), acc["tk"]["metres"]
    for key in BOP19_KEYS:
        assert _same(ours["bop19"][key], tk[key]), key
    for key in BOP24_KEYS:
        assert _same(ours["bop24"][key], tk[key]), key


#: per case: (kind, count) of the warnings the BOP modes give (one line per kind)
WARNED = {
    "allframes": [("unknown_image", 113)],
    "extraobj": [("unknown_object", 107)],
    "dup": [("duplicate", 12)],
    "nonfinite": [("score", 4), ("not_finite", 4)],
    "badrot": [("not_rotation", 6), ("reflection", 3)],
    "times": [("time", None), ("time_mixed", None)],
    "header": [("header_extra", None)],
    "negscore": [("score_negative", None)],
}


@pytest.mark.parametrize("name", sorted(WARNED))
def test_what_the_toolkit_scores_silently_is_said_once_per_kind(acc, name):
    rep = validate_file(acc["paths"][name], bundle=acc["bundle"], bop=True)
    assert rep.ok, rep.format()
    kinds = [w.kind for w in rep.warnings]
    assert len(kinds) == len(set(kinds)), kinds  # one line per kind
    for kind, count in WARNED[name]:
        hit = [w for w in rep.warnings if w.kind == kind]
        assert hit, (kind, rep.format())
        if count is not None:
            assert hit[0].message.startswith(f"{count} rows"), hit[0].message
    # the default rules refuse the same file, once per kind, naming the way to score it
    if name in ("allframes", "extraobj"):
        d = validate_file(acc["paths"][name], bundle=acc["bundle"])
        errs = [q for q in d.errors if q.kind in ("unknown_image", "unknown_object")]
        assert len(errs) == 1 and "--bop19" in errs[0].fix and "GraspNet" not in errs[0].fix
        assert errs[0].message.startswith(f"{WARNED[name][0][1]} rows are for")
        # the hint names the dataset's own ids
        assert ("BOP ids" if name == "allframes" else "(1, 10, 11, 20)") in errs[0].fix
        # u6d-eval's BOP modes record the same count (and score the file as the toolkit:
        # test_scored_with_the_toolkits_figures)
        ours = _ours(acc, name)
        assert ours["results"]["rows_not_in_default_metrics"] == WARNED[name][0][1]
        assert ours["results"]["dropped_invalid_rows"] == 0


@pytest.mark.parametrize("name", SCORED + ["metres"])
def test_files_the_toolkit_accepts_get_no_rejection_warning(acc, name):
    rep = validate_file(acc["paths"][name], bundle=acc["bundle"], bop=True)
    rejects = [w for w in rep.warnings if w.kind == REJECTS]
    expected = name == "empty"  # check_bop_results: "Empty results"; the eval scripts run
    assert acc["checks"][acc["paths"][name].name] is not expected
    assert bool(rejects) is expected, rep.format()


@pytest.mark.parametrize("name", ["reordered", "blank", "floatids", "expids", "spaced",
                                  "gzip", "timediff"])
def test_files_the_toolkit_rejects_are_named(acc, name):
    assert acc["checks"][acc["paths"][name].name] is False  # the toolkit's own verdict
    rep = validate_file(acc["paths"][name], bundle=acc["bundle"], bop=True)
    if name == "timediff":  # rejected here too: the toolkit refuses differing times
        assert [q.kind for q in rep.errors] == ["time_differs"], rep.format()
        return
    rejects = [w for w in rep.warnings if w.kind == REJECTS]
    assert len(rejects) == 1, rep.format()
    assert rep.ok  # u6d-bench still reads it (and says why the toolkit would not)


def test_nan_scores_are_said_once_with_their_count(acc):
    """NaN scores: scored as the toolkit (test_scored_with_the_toolkits_figures), said
    once with the count; the default rules refuse them."""
    path = acc["paths"]["nanscore"]
    n_nan = sum(r.split(",")[3] == "nan" for r in acc["scored"]["nanscore"].splitlines()[1:])
    assert n_nan > 30
    rep = validate_file(path, bundle=acc["bundle"], bop=True)
    assert rep.ok, rep.format()
    hit = [w for w in rep.warnings if w.kind == "score_nan"]
    assert len(hit) == 1 and hit[0].message.startswith(f"{n_nan} rows with NaN scores")
    assert "Python's sort" in hit[0].message
    d = validate_file(path, bundle=acc["bundle"])
    assert not d.ok and {q.kind for q in d.errors} == {"score"}
    assert _ours(acc, "nanscore")["results"]["rows_not_in_default_metrics"] == n_nan


def test_the_nan_case_depends_on_the_replayed_sort(acc, tmp_path):
    """Guards the NaN case: ranking NaN last (as -inf) or dropping those rows gives other
    figures than the toolkit's, so the equality above tests the replay of Python's sort."""
    tk = acc["tk"]["nanscore"]
    body = acc["scored"]["nanscore"].splitlines()
    variants = {"last": [body[0]] + [_set_score(r, "-inf") if r.split(",")[3] == "nan" else r
                                     for r in body[1:]],
                "dropped": [r for r in body if r.split(",")[3] != "nan"]}
    for name, lines in variants.items():
        path = tmp_path / f"{name}_{DATASET}-test.csv"
        path.write_text("\n".join(lines) + "\n")
        acc["paths"][name] = path
        ours = _ours(acc, name)
        differs = [k for k in BOP19_KEYS if not _same(ours["bop19"][k], tk[k])]
        differs += [k for k in BOP24_KEYS if not _same(ours["bop24"][k], tk[k])]
        assert differs, name


def test_the_cases_are_not_trivial(acc):
    """Guards the suite: the cases change what the toolkit computes where they should."""
    tk = acc["tk"]
    assert tk["extraobj"]["bop24_mAP"] != tk["base"]["bop24_mAP"]  # extra objects take cap
    assert tk["times"]["bop19_average_time_per_image"] == -1.0
    assert tk["badrot"]["bop19_average_recall_mssd"] != tk["base"]["bop19_average_recall_mssd"]
    assert tk["metres"]["bop19_average_recall_mssd"] == 0.0


@pytest.mark.parametrize("name", ["nanscore", "base"])
def test_the_bootstrap_at_unit_weights_gives_the_toolkits_maps(acc, name):
    """--ci's BOP24 resampling ranks each object's detections as the toolkit did (NaN
    scores: the replayed order, per threshold), so unit draw counts give its mAPs."""
    from u6d_bench.evaluation.bootstrap_ap import resampled_maps
    from u6d_bench.evaluation.bop24 import bop24
    from u6d_bench.keys import key_codes

    rep = validate_file(acc["paths"][name], bundle=acc["bundle"], bop=True)
    d = bop24(acc["bundle"], rep.bop_table, dataset=DATASET)["_per_det"]
    ei, gi = key_codes(np.stack([d["est_scene"], d["est_im"]], 1),
                       np.stack([d["gt_scene"], d["gt_im"]], 1))
    n_img = int(max(ei.max(initial=-1), gi.max(initial=-1))) + 1
    maps = resampled_maps(d, ei, gi, np.ones((1, n_img)))
    for key in BOP24_KEYS:
        assert abs(maps[key][0] / 100.0 - acc["tk"][name][key]) <= 1e-12, key
