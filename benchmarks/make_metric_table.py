"""Rewrite the metric catalogue table in docs/metrics.md from the catalogue.

    python benchmarks/make_metric_table.py [docs/metrics.md]

The table sits between ``<!-- BEGIN generated:metric-catalogue -->`` and ``<!-- END
generated:metric-catalogue -->``; ``tests/metrics/test_catalogue.py`` fails when the
committed table differs from :func:`u6d_bench.metrics.registry.catalogue_markdown`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from u6d_bench.metrics.registry import replace_docs_table

DOC = Path(__file__).resolve().parent.parent / "docs" / "metrics.md"


def main(argv: list[str]) -> int:
    path = Path(argv[0]) if argv else DOC
    text = path.read_text(encoding="utf-8")
    new = replace_docs_table(text)
    if new != text:
        path.write_text(new, encoding="utf-8")
    print(f"{path}: metric catalogue table {'rewritten' if new != text else 'up to date'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
