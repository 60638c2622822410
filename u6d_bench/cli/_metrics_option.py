"""``--metrics``: its help and default read from the metric catalogue when used, so that
a metric registered at run time (a plugin, a test) is listed like the built-in ones."""

from __future__ import annotations

import click


def metrics_help() -> str:
    """The ``--metrics`` help text, from :data:`u6d_bench.metrics.registry.METRICS`.

    Examples
    --------
    >>> print(metrics_help())  # doctest: +NORMALIZE_WHITESPACE
    Comma-separated: ADD, ADD-S, IADD, ACPD, MCPD, MSSD, MSPD, RE, TE (or a variant:
    iadd_sampled30, mssd_exact, mspd_exact). ACPD/MCPD skip objects without a finite
    symmetry group.
    """
    from u6d_bench.metrics.registry import METRICS

    main = [i.display for i in METRICS.values() if i.variant_of is None]
    variants = [k for k, i in METRICS.items() if i.variant_of is not None]
    skip = [i.display for i in METRICS.values() if i.other_cases == "skip"]
    text = f"Comma-separated: {', '.join(main)}"
    if variants:
        text += f" (or a variant: {', '.join(variants)})"
    text += "."
    if skip:
        text += f" {'/'.join(skip)} skip objects without a finite symmetry group."
    return text


def default_metrics_text() -> str:
    from u6d_bench.metrics.registry import default_metrics

    return ",".join(default_metrics())


class MetricsOption(click.Option):
    """A click option whose help and default follow the catalogue at run time."""

    def get_help_record(self, ctx):
        self.help = metrics_help()
        self.default = default_metrics_text()
        return super().get_help_record(ctx)

    def get_default(self, ctx, call: bool = True):
        return default_metrics_text()
