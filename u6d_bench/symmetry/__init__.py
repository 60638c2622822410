"""Symmetry: the SymmetrySpec type, its file formats, and (``annotate``) the annotator."""

from u6d_bench.symmetry.spec import SymmetryCase, SymmetrySpec

__all__ = ["SymmetryCase", "SymmetrySpec"]
