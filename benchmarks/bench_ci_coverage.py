"""Coverage of `u6d-eval --ci`'s 95 % percentile bootstrap intervals by simulation.

Two generators, resampled exactly as `u6d_bench.evaluation.bootstrap` does (its count
matrices); the share of intervals that contain the true value is the coverage
(docs/evaluation.md, section 8):

* ``independent``: N images with 1-4 instances each, per-instance scores Beta(2, 5)
  (true mean 2/7), images independent (the image bootstrap's own assumption);
* ``ar1``: video-like scenes of consecutive frames (1-4 instances each) with an AR(1)
  per-frame effect ``u_t = rho u_(t-1) + sqrt(1 - rho^2) e_t`` (stationary N(0, 1)); an
  instance is a hit when ``a + u_t + n > 0`` with ``n`` N(0, 1) noise, so the true recall
  is ``Phi(a / sqrt(2))``. Neighbouring frames are correlated: the image bootstrap should
  under-cover and the block bootstrap (``--ci-unit block:N``, and ``block:auto`` with
  each scene's length chosen from the data as ``u6d-eval`` does) should not; under
  strong correlation in short sequences it still does (its few blocks underestimate the
  variance), which the self-normalized intervals (``sn``, the default for video-like
  splits) do not.

    python benchmarks/bench_ci_coverage.py [--sims 1000] [--resamples 1000]
    python benchmarks/bench_ci_coverage.py --model independent --images 60 300
    python benchmarks/bench_ci_coverage.py --model ar1 --scenes 1 --frames 200 --rho 0.9
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from u6d_bench.evaluation.block_length import linearised_series, scene_block_lengths
from u6d_bench.evaluation.bootstrap import (
    Statistic,
    auto_lengths_why,
    evaluate_statistics,
    resample_images,
    with_block_lengths,
)
from u6d_bench.evaluation.self_normalized import (
    half_width,
    normaliser,
    prefix_lengths,
    prefix_weights,
)

#: The AR(1) generator's hit threshold offset a (true recall Phi(a / sqrt 2) = 58.4 %).
OFFSET = 0.3


def _phi(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def ar1_benchmark(rng, n_scenes: int, n_frames: int, rho: float):
    """(scene_id, im_id) per image, instance image index, per-instance hit (0/1), truth."""
    n_img = n_scenes * n_frames
    e = rng.normal(size=(n_scenes, n_frames))
    u = np.empty_like(e)
    u[:, 0] = e[:, 0]
    s = math.sqrt(1.0 - rho * rho)
    for t in range(1, n_frames):
        u[:, t] = rho * u[:, t - 1] + s * e[:, t]
    k = rng.integers(1, 5, n_img)
    image = np.repeat(np.arange(n_img), k)
    hit = (OFFSET + u.reshape(-1)[image] + rng.normal(size=len(image)) > 0).astype(float)
    scene_id = np.repeat(np.arange(n_scenes), n_frames)
    im_id = np.tile(np.arange(n_frames), n_scenes)
    return scene_id, im_id, image, hit, _phi(OFFSET / math.sqrt(2.0))


def independent_benchmark(rng, n_img: int):
    k = rng.integers(1, 5, n_img)
    image = np.repeat(np.arange(n_img), k)
    return np.zeros(n_img), np.arange(n_img), image, rng.beta(2, 5, len(image)), 2 / 7


def coverage(make, units, n_sim: int, n_resamples: int, seed: int) -> dict:
    """Per unit (coverage, mean interval width in points) over ``n_sim`` benchmarks;
    ``block:auto`` also gets the mean of its chosen lengths (frames), under "length"."""
    rng = np.random.default_rng(seed)
    hits = {u: 0 for u in units}
    width = {u: 0.0 for u in units}
    chosen: list[float] = []
    for s in range(n_sim):
        scene_id, im_id, image, x, true = make(rng)
        stat = {"m": Statistic(x, np.ones(len(x)))}
        for u in units:
            res = resample_images(scene_id, im_id, n_resamples, s, unit=u)
            if res.pending:  # as resolve_block_lengths, on the per-frame hits
                n = res.n_images
                z = linearised_series(np.bincount(image, x, n),
                                      np.bincount(image, np.ones(len(x)), n))
                lengths = scene_block_lengths(z, res._scene_images())
                res = with_block_lengths(res, lengths, auto_lengths_why(lengths))
                chosen.append(float(np.mean(lengths)))
            if u == "sn":  # self-normalized, as confidence_intervals does
                n = res.n_images
                est = evaluate_statistics(stat, image, n)["m"]
                t = prefix_lengths(n)
                rec = np.concatenate([evaluate_statistics(stat, image, n, W)["m"]
                                      for W in prefix_weights(n, t)])
                h = half_width(normaliser(rec, t, n, est), n, 0.95)
                lo, hi = max(0.0, est - h) / 100, min(100.0, est + h) / 100
            else:
                # one (scene_id, im_id) per image, in (scene, im_id) order: codes = indices
                reps = evaluate_statistics(stat, image, res.n_images, res.counts)["m"] / 100
                lo, hi = np.percentile(reps, [2.5, 97.5])
            hits[u] += lo <= true <= hi
            width[u] += 100 * (hi - lo) / n_sim
    out = {u: (hits[u] / n_sim, width[u]) for u in units}
    if chosen:
        out["length"] = (float(np.mean(chosen)), float(np.min(chosen)), float(np.max(chosen)))
    return out


def _report(title: str, result: dict, n_sim: int, n_resamples: int) -> None:
    print(title)
    length = result.pop("length", None)
    for u, (c, w) in result.items():
        se = np.sqrt(c * (1 - c) / n_sim)
        print(f"  {u:10s} simulations {n_sim}, resamples {n_resamples}: coverage "
              f"{100 * c:.1f} % (binomial SE {100 * se:.1f}), mean width {w:.2f} points")
    if length is not None:
        print(f"  block:auto chose {length[0]:.1f} frames on average (per benchmark's mean "
              f"over scenes: {length[1]:.1f}-{length[2]:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", choices=["ar1", "independent", "both"], default="both")
    ap.add_argument("--images", type=int, nargs="+", default=[60, 300],
                    help="independent model: images per benchmark")
    ap.add_argument("--scenes", type=int, nargs="+", default=[1, 12],
                    help="ar1 model: scenes per benchmark (each --frames long)")
    ap.add_argument("--frames", type=int, nargs="+", default=[200, 75],
                    help="ar1 model: frames per scene, one per --scenes entry")
    ap.add_argument("--rho", type=float, nargs="+", default=[0.9, 0.7, 0.4, 0.0],
                    help="ar1 model: lag-1 correlation of the per-frame effect")
    ap.add_argument("--block", type=int, default=20)
    ap.add_argument("--sims", type=int, default=1000)
    ap.add_argument("--resamples", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    if args.model in ("independent", "both"):
        for n in args.images:
            r = coverage(lambda rng, n=n: independent_benchmark(rng, n), ["image"],
                         args.sims, args.resamples, args.seed)
            _report(f"independent: {n} images", r, args.sims, args.resamples)
    if args.model in ("ar1", "both"):
        for n_sc, n_fr in zip(args.scenes, args.frames):
            for rho in args.rho:
                units = (["image", f"block:{args.block}", "block:auto", "sn"]
                         + (["scene"] if n_sc > 1 else []))
                r = coverage(lambda rng, a=n_sc, b=n_fr, c=rho: ar1_benchmark(rng, a, b, c),
                             units, args.sims, args.resamples, args.seed)
                _report(f"ar1: {n_sc} scene(s) x {n_fr} frames, rho {rho:g}", r,
                        args.sims, args.resamples)


if __name__ == "__main__":
    main()
