import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from shapes import SHAPES, perturb  # noqa: E402

from u6d_bench.symmetry.annotate import Options, annotate_mesh  # noqa: E402

DATA = Path(__file__).parents[2] / "data" / "symmetry"
#: Fewer samples than the CLI default keep the suite fast; classification is unchanged.
#: The must-classify shapes carry 0.5 % RMS noise, so ``auto`` would take them for scans
#: (2.5 %); they are checked at the CAD tolerance of 1 %, the stricter test.
FAST = Options(tol_rel=0.01, n_reference=15_000, n_probes=1_200)

_cache: dict = {}


def annotated(name: str, seed: int = 1, options: Options = FAST):
    """(clean mesh, noisy mesh, R, t, Annotation) for a named test shape, cached."""
    key = (name, seed, options)
    if key not in _cache:
        clean = SHAPES[name][0]()
        noisy, R, t = perturb(clean, seed)
        _cache[key] = (clean, noisy, R, t, annotate_mesh(noisy, options))
    return _cache[key]


@pytest.fixture
def rng():
    return np.random.default_rng(0)
