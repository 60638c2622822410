"""Pose errors (ADD, ADD-S, ACPD, MCPD, exact IADD, MSSD, MSPD, re, te) and AUC.

Pure functions over numpy arrays, batched: rotations (B, 3, 3), translations (B, 3) in
metres, evaluation points (N, 3) in metres in the model frame; each returns (B,) errors.
See ``docs/metrics.md`` for the definitions and how they relate to the paper, the authors'
code, BOP and the YCB-Video toolbox.
"""

from u6d_bench.metrics.distances import acpd, add, add_s, mcpd
from u6d_bench.metrics.iadd import iadd
from u6d_bench.metrics.maximum import mspd, mssd
from u6d_bench.metrics.registry import (
    METRICS,
    MetricInfo,
    get_metric,
    register_metric,
    unregister_metric,
)
from u6d_bench.metrics.rotation_translation import re, te

__all__ = [
    "METRICS",
    "MetricInfo",
    "acpd",
    "add",
    "add_s",
    "get_metric",
    "iadd",
    "mcpd",
    "mspd",
    "mssd",
    "re",
    "register_metric",
    "te",
    "unregister_metric",
]
