"""Dataset loaders (GraspNet-1Billion, YCB-Video, any BOP dataset, the synthetic part) and
the benchmark bundle (``.u6d``) that evaluation reads.

Loaders only read: each turns one layout into the same records (ObjectModel, Frame,
GTInstance); :mod:`.registry` lists the kinds and :func:`open_dataset` picks one.
:mod:`.bundle` writes, loads and verifies bundles (the file format), :mod:`.store`
registers and finds them; :mod:`.build` turns a loader into a bundle.
"""

from u6d_bench.datasets.base import Dataset
from u6d_bench.datasets.bundle import bundle_id, load_bundle, verify_bundle, write_bundle
from u6d_bench.datasets.registry import dataset_for_bundle, open_dataset
from u6d_bench.datasets.store import default_data_dir, find_bundle, list_bundles, register_bundle
from u6d_bench.datasets.visibility import require_visibility
from u6d_bench.records import Bundle, Manifest

__all__ = [
    "Bundle",
    "Dataset",
    "Manifest",
    "bundle_id",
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
