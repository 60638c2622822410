"""The quantiles of the self-normalized statistic's limit, for
``u6d_bench/evaluation/self_normalized.py`` (its ``QUANTILES`` table is this script's
output).

Under weak dependence the self-normalized statistic of a mean (Lobato 2001; Shao 2010)

    U_n = n (mean - mu)^2 / (n^-2 sum_t (S_t - t mean)^2)

converges to ``U = W(1)^2 / int_0^1 (W(r) - r W(1))^2 dr`` (W a standard Brownian
motion), which has no closed form: its quantiles are simulated here with random walks of
``--steps`` steps. Lobato (2001, Table 1) gives 28.31, 45.40 and 99.76 at 90, 95 and
99 %; tests/evaluation/test_self_normalized.py checks the table against those.

    python benchmarks/sn_critical_values.py [--paths 400000] [--steps 2000] [--seed 20261225]

Prints the probabilities and quantiles as Python literals (about 40 s on 2 cores).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

#: The probabilities of the table: every percent, and the far tail for small p-values.
PROBABILITIES = tuple(round(p, 4) for p in
                      [i / 100 for i in range(1, 100)] + [0.995, 0.9975, 0.999])


def simulate(paths: int, steps: int, seed: int, chunk: int = 5000) -> np.ndarray:
    """``paths`` draws of U from random walks of ``steps`` steps."""
    rng = np.random.default_rng(seed)
    r = np.arange(1, steps + 1) / steps
    out = []
    for start in range(0, paths, chunk):
        b = min(chunk, paths - start)
        walk = np.cumsum(rng.standard_normal((b, steps)), axis=1) / np.sqrt(steps)
        end = walk[:, -1:]
        bridge = walk - r * end
        out.append(end[:, 0] ** 2 / np.mean(bridge ** 2, axis=1))
    return np.concatenate(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paths", type=int, default=400_000)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=20261225)
    args = ap.parse_args()
    t0 = time.perf_counter()
    u = simulate(args.paths, args.steps, args.seed)
    q = np.quantile(u, PROBABILITIES)
    print(f"# {args.paths} paths of {args.steps} steps, seed {args.seed}, "
          f"{time.perf_counter() - t0:.1f} s")
    print("PROBABILITIES = (" + ", ".join(f"{p:g}" for p in PROBABILITIES) + ")")
    print("QUANTILES = (" + ", ".join(f"{v:.4g}" for v in q) + ")")
    for p in (0.9, 0.95, 0.99):
        print(f"# {p:.0%}: {np.quantile(u, p):.2f}")


if __name__ == "__main__":
    main()
