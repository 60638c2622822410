"""The visible-fraction histogram of each synthetic preset (docs/synthetic.md's table).

Generates each preset (optionally fewer scenes/frames) into a temporary folder and
counts every GT instance of its ``scene_gt_info.json`` files (including those under
BOP's 0.1 target threshold, which a bundle leaves out) per bin of visible fraction.

    python benchmarks/synth_visibility.py [--presets tiny clutter] [--scenes 5] [--frames 4]
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from u6d_bench.datasets.synth import make_synthetic
from u6d_bench.datasets.visibility import visibility_histogram


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["tiny", "small", "clutter-tiny", "clutter"])
    ap.add_argument("--scenes", type=int, default=None)
    ap.add_argument("--frames", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"# {platform.processor() or platform.machine()}, seed {args.seed}, "
          f"scenes {args.scenes or 'preset'}, frames {args.frames or 'preset'}")
    rows = []
    for preset in args.presets:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            root = make_synthetic(Path(tmp) / "t", preset=preset, seed=args.seed,
                                  scenes=args.scenes, frames=args.frames)
            vis = [e["visib_fract"] for f in sorted(root.glob("*/*/scene_gt_info.json"))
                   for ims in json.loads(f.read_text()).values() for e in ims]
            layout = json.loads((root / "u6d_synth.json").read_text())["layout"]
            h = visibility_histogram(np.array(vis))
            rows.append((preset, layout, len(vis), h, time.perf_counter() - t0))
    print("| preset | layout | instances | " + " | ".join(rows[0][3]["bins"])
          + " | under 0.5 |")
    print("|---|---|---|" + "---|" * (len(rows[0][3]["bins"]) + 1))
    for preset, layout, n, h, sec in rows:
        cells = " | ".join(f"{100 * f:.0f} %" for f in h["fractions"])
        print(f"| {preset} | {layout} | {n} | {cells} | {100 * h['share_below_0.5']:.0f} % |"
              f"  <!-- {sec:.0f} s -->")


if __name__ == "__main__":
    main()
