"""Dataset loaders (GraspNet-1Billion, YCB-Video, any BOP dataset, the synthetic part) and
the benchmark bundle (``.u6d``) that evaluation reads.

Loaders only read: each turns one layout into the same records (ObjectModel, Frame,
GTInstance); :func:`open_dataset` picks one by kind. :mod:`.bundle` writes, loads,
verifies, registers and finds bundles; :mod:`.build` turns a loader into a bundle.
"""

from u6d_bench.datasets.base import Dataset, dataset_for_bundle, open_dataset
from u6d_bench.datasets.bundle import (
    Bundle,
    default_data_dir,
    find_bundle,
    list_bundles,
    load_bundle,
    register_bundle,
    verify_bundle,
    write_bundle,
)
from u6d_bench.datasets.visibility import require_visibility

__all__ = [
    "Bundle",
    "Dataset",
    "dataset_for_bundle",
    "open_dataset",
    "default_data_dir",
    "find_bundle",
    "list_bundles",
    "load_bundle",
    "register_bundle",
    "require_visibility",
    "verify_bundle",
    "write_bundle",
]
