"""--ci-unit: image, scene, block:N and block:auto resamples, the default per split and its reason,
coverage under correlated frames (AR(1)), Holm's adjustment and 'almost identical'."""

import dataclasses

import numpy as np
import pytest
from click.testing import CliRunner

from benchmarks.bench_ci_coverage import ar1_benchmark, coverage
from tests.evaluation.lmo import gt_results
from u6d_bench.cli.eval import main
from u6d_bench.errors import U6DError
from u6d_bench.evaluation import evaluate
from u6d_bench.evaluation.bootstrap import (
    adjust_paired,
    default_ci_unit,
    holm,
    paired_test,
    parse_ci_unit,
    replicates,
    resample_images,
    resampling_for,
    resolve_block_lengths,
)
from u6d_bench.results import write_results


def _ids(n_scenes, n_frames):
    return np.repeat(np.arange(n_scenes), n_frames), np.tile(np.arange(n_frames), n_scenes)


@pytest.mark.parametrize("text, unit", [("image", "image"), (" Scene ", "scene"),
                                        ("block:20", "block:20"), ("BLOCK:007", "block:7"),
                                        ("block", "block:auto"), ("Block:Auto", "block:auto"),
                                        ("sn", "sn"), ("Self-Normalized", "sn")])
def test_units_parse(text, unit):
    assert parse_ci_unit(text) == unit


@pytest.mark.parametrize("text", ["images", "blocks", "block:0", "block:-3", "block:x",
                                  "block:autox"])
def test_bad_units_name_the_choices(text):
    with pytest.raises(U6DError, match="image, scene, block:N .*block:auto .* or sn"):
        parse_ci_unit(text)


def test_defaults_per_split_structure_with_reasons():
    one = np.arange(50)  # every image its own scene
    assert default_ci_unit(one)[0] == "image"
    video = np.zeros(190, int)  # LM-O: one sequence
    unit, why = default_ci_unit(video)
    assert unit == "sn" and "1 scene of 190 frames" in why and "correlated" in why
    assert "self-normalized" in why
    short = np.zeros(40, int)  # nothing to choose, whatever the frames
    assert default_ci_unit(short)[0] == "sn"
    graspnet = np.repeat(np.arange(3), 256)
    unit, why = default_ci_unit(graspnet, "graspnet")
    assert unit == "scene" and "256 views of one static layout" in why
    many = np.repeat(np.arange(40), 10)
    unit, why = default_ci_unit(many)
    assert unit == "scene" and "40 scenes" in why


def test_scene_and_block_resamples_keep_their_structure():
    scene_id, im_id = _ids(3, 30)
    res = resample_images(scene_id, im_id, 50, 0, unit="scene")
    C = res.counts
    per_scene = C.reshape(50, 3, 30)
    # a scene is drawn whole: every frame of a scene has the same count
    assert (per_scene == per_scene[:, :, :1]).all()
    assert (per_scene[:, :, 0].sum(axis=1) == 3).all()
    res = resample_images(scene_id, im_id, 50, 0, unit="block:7")
    C = res.counts.reshape(50, 3, 30)
    # within each scene as many frames as it has, drawn in runs of consecutive frames
    assert (C.sum(axis=2) == 30).all()
    assert not (C == C[:, :, :1]).all()
    again = resample_images(scene_id, im_id, 50, 0, unit="block:7").counts
    assert np.array_equal(again.reshape(50, 3, 30), C)  # seeded


def test_block_bootstrap_draws_consecutive_frames():
    # one scene of 10 frames, blocks of 5: each resample is two circular runs of 5
    # consecutive frames (wrapping around the end)
    C = resample_images(*_ids(1, 10), 40, 1, unit="block:5").counts
    runs = [np.roll(np.r_[np.ones(5), np.zeros(5)], s) for s in range(10)]
    pairs = {tuple(a + b) for a in runs for b in runs}
    assert all(tuple(row) in pairs for row in C)
    assert len({tuple(row) for row in C}) > 5  # and the starts vary
    with pytest.raises(U6DError, match="no scene has more than 11 frames"):
        resample_images(*_ids(2, 10), 20, 1, unit="block:11")


def test_scene_unit_needs_two_scenes():
    with pytest.raises(U6DError, match="at least 2 scenes"):
        resample_images(*_ids(1, 50), 20, 0, unit="scene")


def test_image_bootstrap_under_covers_correlated_frames_and_blocks_recover_most():
    # 150 seeded simulations of one 200-frame sequence with an AR(1) frame effect (rho
    # 0.9, as in the benchmark; docs/evaluation.md records 200 simulations x 500
    # resamples: image 52 %, block:20 79 %). Binomial SE over 150 simulations: 4 points
    # at 50 %, 3.3 at 80 %. The image bootstrap ignores the correlation and covers about
    # half the time; blocks of 20 frames recover most of it (a little short of 95 %: at
    # rho 0.9 the correlation reaches over ~20 frames).
    # block:auto (the default, Politis-White per scene) does about as well (recorded:
    # 76.5 %): still short of 95 %, as every block length is here (block:40: 79.5 %).
    res = coverage(lambda rng: ar1_benchmark(rng, 1, 200, 0.9),
                   ["image", "block:20", "block:auto"], 150, 200, 7)
    (c_img, w_img), (c_blk, w_blk) = res["image"], res["block:20"]
    assert c_img < 0.75, res
    assert c_blk > 0.70 and c_blk - c_img > 0.15, res
    assert w_blk > 1.5 * w_img, res  # the honest interval is wider
    c_auto, w_auto = res["block:auto"]
    assert c_auto > 0.65 and c_auto - c_img > 0.15 and w_auto > 1.5 * w_img, res
    assert res["length"][0] > 8, res  # mean chosen length (frames): well above 1


def test_without_correlation_every_unit_covers():
    # rho 0: the image bootstrap is right, blocks lose a few points (the recorded run:
    # 94.5 % and 88.5 %); band 95 - 6 -+ 3.5 SE of 150 simulations, capped at 99.5 %
    # block:auto chooses short blocks here (recorded: 2 frames on average, 94 %)
    res = coverage(lambda rng: ar1_benchmark(rng, 1, 200, 0.0),
                   ["image", "block:20", "block:auto"], 150, 200, 7)
    assert res.pop("length")[0] < 4, res
    for c, _ in res.values():
        assert 0.80 <= c <= 0.995, res


def test_holm_matches_the_textbook_step_down():
    # Holm 1979: sorted p (0.01, 0.02, 0.03, 0.5), m = 4: 4 x 0.01, 3 x 0.02, 2 x 0.03,
    # 1 x 0.5, made monotone
    p = [0.03, 0.5, 0.01, 0.02]
    assert holm(p) == pytest.approx([0.06, 0.5, 0.04, 0.06])
    assert holm([0.9, 0.8]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm([0.04, 0.01]) == pytest.approx([0.04, 0.02])  # 2 x 0.01, then max(.., 0.04)
    assert len(holm([])) == 0


def _noisy(bundle, sigma_m, seed, rows=None):
    rng = np.random.default_rng(seed)
    r = gt_results(bundle)
    shift = rng.normal(size=r.t_m.shape) * sigma_m
    if rows is not None:  # perturb only these rows, the rest is the other file's
        keep = np.ones(len(shift), bool)
        keep[rows] = False
        shift[keep] = 0.0
    return dataclasses.replace(r, t_m=r.t_m + shift)


def test_almost_identical_files_get_no_verdict_and_holm_counts_the_rest(lmo_bundle):
    base = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.0, 0), metrics=["ADD"])
    # two rows changed: most block resamples miss both, the difference is 0 there
    near = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.05, 1, rows=[3, 4]), metrics=["ADD"])
    far = evaluate(lmo_bundle, _noisy(lmo_bundle, 0.01, 2), metrics=["ADD"])
    res = resolve_block_lengths(resampling_for(lmo_bundle, 200, 0, "block:auto"), base)
    assert res.unit == "block:auto" and res.lengths is not None
    r0, r1, r2 = (replicates(ev, res) for ev in (base, near, far))
    tests = adjust_paired({"near - base": paired_test(r1, r0, res),
                           "far - base": paired_test(r2, r0, res)})
    n = tests["near - base"]["differences"]["ADD"]["auc_pooled"]
    assert n["almost_identical"] and n["zero_share"] >= 0.025
    assert not n["significant"] and n["p_holm"] is None
    f = tests["far - base"]["differences"]["ADD"]["auc_pooled"]
    assert not f["almost_identical"] and f["significant"] and f["significant_holm"]
    # the family: every (pair, score) with a p-value, the almost identical ones left out
    fam = [v for t in tests.values() for g in t["differences"].values() for v in g.values()
           if v["p_holm"] is not None]
    assert tests["far - base"]["tests"] == len(fam) >= 1
    assert [v["p_holm"] for v in fam] == pytest.approx(list(holm([v["p_value"]
                                                                   for v in fam])))


def test_cli_prints_the_unit_and_refuses_a_unit_without_ci(lmo_bundle, tmp_path):
    a = tmp_path / "a.csv"
    write_results(a, _noisy(lmo_bundle, 0.008, 0))
    base = [str(a), "--bundle", str(lmo_bundle.path), "--metrics", "ADD", "--no-plots",
            "--out", str(tmp_path / "o")]
    r = CliRunner().invoke(main, base + ["--ci-unit", "image"])
    assert r.exit_code == 2 and "--ci-unit without --ci" in r.output
    r = CliRunner().invoke(main, base + ["--ci", "--ci-resamples", "50", "--ci-unit",
                                         "image"])
    assert r.exit_code == 0, r.output
    assert "unit image" in r.output and "asked for (--ci-unit)" in r.output
    r = CliRunner().invoke(main, base + ["--ci", "--ci-resamples", "50"])
    flat = " ".join(r.output.split())
    assert "unit sn" in flat and "default: 1 scene of 190 frames" in flat
    assert "self-normalized over the frames of 1 scene" in " ".join(r.output.split())
    r = CliRunner().invoke(main, base + ["--ci", "--ci-resamples", "50", "--ci-unit",
                                         "block:auto"])
    assert "unit block:auto" in r.output and "asked for (--ci-unit)" in " ".join(
        r.output.split())
    # the chosen length and why, printed with the interval
    assert "consecutive frames resampled" in " ".join(r.output.split())
    assert "chosen from the data: Politis & White (2004)" in " ".join(r.output.split())
    r = CliRunner().invoke(main, base + ["--ci", "--ci-resamples", "50", "--ci-unit",
                                         "block:5"])  # block:N still as asked
    assert r.exit_code == 0 and "unit block:5" in r.output, r.output
    assert "blocks of 5 consecutive frames" in " ".join(r.output.split())
    r = CliRunner().invoke(main, base + ["--ci", "--ci-unit", "scene"])
    assert r.exit_code == 2 and "at least 2 scenes" in r.output
