"""Coverage of `u6d-eval --ci`'s 95 % percentile bootstrap intervals by simulation.

Synthetic benchmarks of N images with 1-4 instances each, per-instance scores Beta(2, 5)
(true mean 2/7), resampled by image exactly as `u6d_bench.evaluation.bootstrap` does; the
share of intervals that contain the true mean is the coverage (docs/evaluation.md, 7).

    python benchmarks/bench_ci_coverage.py [--images 60 300] [--sims 2000] [--resamples 1000]
"""

from __future__ import annotations

import argparse

import numpy as np

from u6d_bench.evaluation.bootstrap import Statistic, evaluate_statistics, resample_images


def coverage(n_img: int, n_sim: int, n_resamples: int, seed: int) -> float:
    rng = np.random.default_rng(seed)
    true = 2 / 7
    hits = 0
    for s in range(n_sim):
        k = rng.integers(1, 5, n_img)
        image = np.repeat(np.arange(n_img), k)
        x = rng.beta(2, 5, len(image))
        res = resample_images(np.zeros(n_img), np.arange(n_img), n_resamples, s)
        stat = {"m": Statistic(x, np.ones(len(x)))}
        reps = evaluate_statistics(stat, image, n_img, res.counts)["m"] / 100
        lo, hi = np.percentile(reps, [2.5, 97.5])
        hits += lo <= true <= hi
    return hits / n_sim


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, nargs="+", default=[60, 300])
    ap.add_argument("--sims", type=int, default=2000)
    ap.add_argument("--resamples", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    for n in args.images:
        c = coverage(n, args.sims, args.resamples, args.seed)
        se = np.sqrt(c * (1 - c) / args.sims)
        print(f"images {n}, simulations {args.sims}, resamples {args.resamples}: "
              f"coverage {100 * c:.1f} % (binomial SE {100 * se:.1f})")


if __name__ == "__main__":
    main()
