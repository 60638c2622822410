"""The metric catalogue: one :class:`MetricInfo` per metric, the single description of it.

Everything that names or calls a metric reads it from here: the evaluator (how to call
it, which objects it skips, whether it gets an AUC), ``u6d-eval --metrics`` (its help
and default), the report's columns (the names in ``scores.json``), the leaderboard's
headline columns and the table in ``docs/metrics.md`` (:func:`catalogue_markdown`).
Adding a metric is one function, one entry (in :data:`METRICS` below, or
:func:`register_metric` at run time) and one test; see "Adding a metric" in
``docs/metrics.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Set
from dataclasses import KW_ONLY, dataclass, field, replace
from typing import Any

from u6d_bench.errors import U6DError

#: The arguments a metric function may take, in the order it takes them positionally.
ARGUMENTS = ("R_e", "t_e", "R_g", "t_g", "points", "spec", "K")
#: What the symmetry cases are, for messages and the docs table.
CASE_NAMES = {1: "no symmetry", 2: "a finite group", 3: "a continuous axis", 4: "a sphere"}
#: ``other_cases``: what the evaluator does with an object whose case is not in ``cases``.
OTHER_CASES = ("own", "skip")


@dataclass(frozen=True)
class MetricInfo:
    """What one metric measures, how it is called and where it is shown.

    Attributes
    ----------
    name : str
        Registry key: the column prefix in the errors table (``<name>_m``) and the name
        :func:`get_metric` takes.
    unit : str
        "m", "deg" or "px" (errors in metres are shown in millimetres).
    needs_K : bool
        Whether the function takes the camera matrix (argument ``K``).
    needs_spec : bool
        Whether the function takes the object's SymmetrySpec (argument ``spec``).
    cases : tuple of int
        Symmetry cases (1 none, 2 finite, 3 axis, 4 sphere) the metric honours exactly;
        for other cases it ignores the symmetry, samples it, or refuses (see ``note``
        and ``other_cases``).
    function : str
        ``module:attr`` of the implementation (imported when first used).
    note : str
        One line for the docs table: what the metric does outside ``cases``.
    lower_is_better : bool
    display : str
        The name in ``scores.json``, reports and on the command line (default: the key
        upper-cased, ``_`` -> ``-``: ``mssd_exact`` -> ``MSSD-EXACT``).
    aliases : tuple of str
        Further command-line spellings (case-insensitive, ``_`` read as ``-``).
    variant_of : str, optional
        Key of the metric this one is a variant of (another mode or sampling of the same
        function): variants are listed after the main metrics, by key.
    args : tuple of str
        Positional arguments of the function, a subsequence of :data:`ARGUMENTS`
        (default: the five pose and point arrays, then ``spec`` and ``K`` as
        ``needs_spec``/``needs_K`` say).
    continuous_steps : bool
        Whether the function takes the evaluator's ``continuous_steps`` keyword.
    other_cases : "own" or "skip"
        For an object whose case is not in ``cases``: "own", the function handles it
        (ignores the symmetry, samples it or refuses with an error); "skip", the object
        is excluded from the metric (with the reason in ``scores.json``) unless
        ``continuous_steps`` is given, which samples continuous symmetries.
    options : dict
        Keyword arguments bound by :func:`get_metric` (e.g. ``{"mode": "exact"}``).
    auc : "metres" or None
        AUC threshold kind: "metres" gets an AUC (relative to the object's size or
        absolute, both in metres; default for unit "m"), None gets none (px, deg).
    default : bool
        Evaluated when no metrics are asked for.
    leaderboard : str, optional
        Key of the metric's headline column on the leaderboard (stored in databases and
        URLs: never change one); None: not a headline metric.
    leaderboard_order : int
        Position among the headline columns (lower first; ties in catalogue order).
    """

    name: str
    unit: str
    needs_K: bool
    needs_spec: bool
    cases: tuple[int, ...]
    function: str
    note: str
    lower_is_better: bool = True
    _: KW_ONLY
    display: str = ""
    aliases: tuple[str, ...] = ()
    variant_of: str | None = None
    args: tuple[str, ...] = ()
    continuous_steps: bool = False
    other_cases: str = "own"
    options: dict = field(default_factory=dict, hash=False)
    auc: str | None = "auto"
    default: bool = False
    leaderboard: str | None = None
    leaderboard_order: int = 100

    def __post_init__(self):
        # Derived defaults (a frozen dataclass sets them through object.__setattr__).
        if not self.display:
            object.__setattr__(self, "display", self.name.upper().replace("_", "-"))
        if not self.args:
            args = ARGUMENTS[:5] + (("spec",) if self.needs_spec else ()) + (
                ("K",) if self.needs_K else ())
            object.__setattr__(self, "args", args)
        if self.auc == "auto":
            object.__setattr__(self, "auc", "metres" if self.unit == "m" else None)
        object.__setattr__(self, "aliases", tuple(self.aliases))
        object.__setattr__(self, "cases", tuple(int(c) for c in self.cases))
        self._check()

    def _check(self) -> None:
        def bad(why: str, hint: str):
            raise U6DError(f"metric {self.name!r}: {why}", hint=hint)

        if not self.name or self.name != self.name.lower() or " " in self.name:
            bad("the key must be lower case without spaces", "e.g. 'centroid'.")
        if self.unit not in ("m", "deg", "px"):
            bad(f"unknown unit {self.unit!r}", "use m, deg or px (metres inside the library).")
        if [a for a in ARGUMENTS if a in self.args] != list(self.args):
            bad(f"args {self.args} are not in the order {ARGUMENTS}",
                "list the arguments the function takes, in that order.")
        if ("spec" in self.args) != self.needs_spec or ("K" in self.args) != self.needs_K:
            bad("needs_spec / needs_K disagree with args", "name 'spec' / 'K' in args.")
        if not self.cases or not set(self.cases) <= set(CASE_NAMES):
            bad(f"cases {self.cases} are not symmetry cases", "use some of 1, 2, 3, 4.")
        if self.other_cases not in OTHER_CASES:
            bad(f"other_cases {self.other_cases!r}", "use 'own' or 'skip'.")
        if self.other_cases == "skip" and not self.continuous_steps:
            bad("a skipping metric must take continuous_steps (which lifts the skip)",
                "set continuous_steps=True or other_cases='own'.")
        if self.auc not in ("metres", None) or (self.auc and self.unit != "m"):
            bad(f"auc {self.auc!r} with unit {self.unit!r}",
                "only metres metrics get an AUC (auc='metres'); others auc=None.")

    @property
    def spellings(self) -> tuple[str, ...]:
        """Every command-line spelling, normalised (upper case, ``_`` -> ``-``)."""
        out = [self.display, *self.aliases]
        return tuple(dict.fromkeys(_norm(s) for s in out))

    def supports(self, case: int, continuous_steps: int | None = None) -> bool:
        """Whether the evaluator computes this metric for an object of symmetry ``case``.

        Examples
        --------
        >>> from u6d_bench.metrics.registry import METRICS
        >>> METRICS["acpd"].supports(3), METRICS["acpd"].supports(3, 30)
        (False, True)
        >>> METRICS["add"].supports(4)  # symmetry ignored: computed for every object
        True
        """
        return (int(case) in self.cases or self.other_cases != "skip"
                or bool(continuous_steps))

    def unsupported_reason(self, spec, continuous_steps: int | None = None) -> str | None:
        """Why an object with symmetry ``spec`` is excluded, or None if it is not."""
        if self.supports(spec.case, continuous_steps):
            return None
        need = ("a finite symmetry group" if set(self.cases) <= {1, 2} else
                " or ".join(CASE_NAMES[c] for c in self.cases))
        return (f"{self.display} needs {need}; object has {spec.group_name} "
                f"(use IADD, or pass continuous_steps to sample)")


def _norm(name: str) -> str:
    return name.strip().upper().replace("_", "-")


_M = "u6d_bench.metrics"
_SAMPLED = "Finite groups; continuous sets only sampled (continuous_steps)."

#: The catalogue: key -> MetricInfo, in the order the help, reports and docs list them
#: (main metrics first, then variants). Add entries here or with :func:`register_metric`.
METRICS: dict[str, MetricInfo] = {
    m.name: m
    for m in (
        MetricInfo("add", "m", False, False, (1,), f"{_M}.distances:add",
                   "ADD; symmetry ignored.", display="ADD", default=True,
                   leaderboard="add", leaderboard_order=1),
        MetricInfo("add_s", "m", False, False, (1, 2, 3, 4), f"{_M}.distances:add_s",
                   "ADD-S (GT point -> nearest estimated point); symmetry-agnostic, "
                   "lower bound of IADD.", display="ADD-S", aliases=("ADDS", "ADI"),
                   default=True, leaderboard="adds", leaderboard_order=2),
        MetricInfo("iadd", "m", False, True, (1, 2, 3, 4), f"{_M}.iadd:iadd",
                   "Exact infimum of ADD over the symmetry set (the paper's metric).",
                   display="IADD", continuous_steps=True, default=True,
                   leaderboard="iadd", leaderboard_order=0),
        MetricInfo("acpd", "m", False, True, (1, 2), f"{_M}.distances:acpd", _SAMPLED,
                   display="ACPD", continuous_steps=True, other_cases="skip", default=True,
                   leaderboard="acpd", leaderboard_order=3),
        MetricInfo("mcpd", "m", False, True, (1, 2), f"{_M}.distances:mcpd", _SAMPLED,
                   display="MCPD", continuous_steps=True, other_cases="skip"),
        MetricInfo("mssd", "m", False, True, (1, 2), f"{_M}.maximum:mssd",
                   "BOP mode: continuous symmetries sampled at 315 angles (overestimates).",
                   display="MSSD", options={"mode": "bop"}),
        MetricInfo("mspd", "px", True, True, (1, 2), f"{_M}.maximum:mspd",
                   "BOP mode: continuous symmetries sampled at 315 angles.",
                   display="MSPD", options={"mode": "bop"}),
        MetricInfo("re", "deg", False, True, (1, 2, 3, 4), f"{_M}.rotation_translation:re",
                   "BOP rotation error, min over the symmetry set (closed form for axes).",
                   display="RE", args=("R_e", "R_g", "spec")),
        MetricInfo("te", "m", False, True, (1, 2, 3, 4), f"{_M}.rotation_translation:te",
                   "BOP translation error, min over the symmetry set (depends on the "
                   "model origin).", display="TE", args=("R_e", "t_e", "R_g", "t_g", "spec")),
        MetricInfo("iadd_sampled30", "m", False, True, (1, 2), f"{_M}.iadd:iadd",
                   "The authors' sampled IADD (continuous_steps=30): an upper bound.",
                   variant_of="iadd", options={"continuous_steps": 30}),
        MetricInfo("mssd_exact", "m", False, True, (1, 2, 3, 4), f"{_M}.maximum:mssd",
                   "mode='exact': continuous minimum.", variant_of="mssd",
                   options={"mode": "exact"}),
        MetricInfo("mspd_exact", "px", True, True, (1, 2, 3), f"{_M}.maximum:mspd",
                   "mode='exact': axis minimum by a 1 degree scan + golden-section "
                   "refinement; spheres refused.", variant_of="mspd",
                   options={"mode": "exact"}),
    )
}

#: Functions given to :func:`register_metric` (the catalogue's others are imported lazily).
_FUNCTIONS: dict[str, Callable] = {}


class _Live:
    """A read-only collection recomputed from the catalogue on each use, so that names
    kept for existing callers (``OPTIONS``, ``ALIASES``, ``DISPLAY``, ``FINITE_ONLY``)
    follow registrations."""

    def __init__(self, build: Callable[[], Any]):
        self._build = build

    def __iter__(self) -> Iterator:
        return iter(self._build())

    def __len__(self) -> int:
        return len(self._build())

    def __repr__(self) -> str:
        return repr(self._build())


class _View(_Live, Mapping):
    def __getitem__(self, k):
        return self._build()[k]


class _SetView(_Live, Set):
    def __contains__(self, k) -> bool:
        return k in self._build()


#: Keyword arguments that make a catalogue entry from its function (from ``options``).
OPTIONS: Mapping[str, dict] = _View(
    lambda: {k: dict(i.options) for k, i in METRICS.items() if i.options})
#: Command-line spelling (upper case, ``-``) -> key.
ALIASES: Mapping[str, str] = _View(
    lambda: {s: k for k, i in METRICS.items() for s in i.spellings})
#: Key -> display name of the main metrics (the variants are named by key).
DISPLAY: Mapping[str, str] = _View(
    lambda: {k: i.display for k, i in METRICS.items() if i.variant_of is None})
#: Keys of the metrics that skip objects outside their cases (finite groups: ACPD, MCPD).
FINITE_ONLY: Set[str] = _SetView(
    lambda: {k for k, i in METRICS.items() if i.other_cases == "skip"})


def register_metric(info: MetricInfo, function: Callable | None = None, *,
                    replace_existing: bool = False) -> MetricInfo:
    """Add a metric to the catalogue at run time (a plugin, a test).

    Parameters
    ----------
    info : MetricInfo
        Its description; ``info.function`` may be empty when ``function`` is given.
    function : callable, optional
        The implementation (else imported from ``info.function``, ``module:attr``).
    replace_existing : bool
        Allow replacing an entry of the same key.

    Returns
    -------
    MetricInfo
        The entry as stored (``function`` filled in from the callable).

    Raises
    ------
    U6DError
        The key or a spelling is taken, or nothing says where the function is.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.metrics import MetricInfo, register_metric, unregister_metric
    >>> def centroid(R_e, t_e, R_g, t_g, points):  # distance of the moved centroids
    ...     c = points.mean(axis=0)
    ...     return np.linalg.norm((R_e - R_g) @ c + (t_e - t_g), axis=1)
    >>> info = register_metric(MetricInfo(
    ...     "centroid", "m", False, False, (1, 2, 3, 4), "", "Centroid distance."),
    ...     centroid)
    >>> info.display, info.auc, info.function.split(":")[-1]
    ('CENTROID', 'metres', 'centroid')
    >>> from u6d_bench.metrics.registry import metric_key
    >>> metric_key("Centroid")
    'centroid'
    >>> unregister_metric("centroid").name
    'centroid'
    """
    if function is None and ":" not in info.function:
        raise U6DError(f"metric {info.name!r}: no function",
                       hint="pass the callable, or function='module:attr' in MetricInfo.")
    if function is not None and not info.function:
        info = replace(info, function=f"{function.__module__}:{function.__qualname__}")
    if info.name in METRICS and not replace_existing:
        raise U6DError(f"metric {info.name!r} is already in the catalogue",
                       hint="choose another key, or unregister_metric() it first.")
    taken = {s: k for s, k in ALIASES.items() if k != info.name}
    clash = [s for s in info.spellings if s in taken]
    if clash:
        raise U6DError(f"metric {info.name!r}: the name {clash[0]} already means "
                       f"{taken[clash[0]]!r}", hint="choose another display name or alias.")
    if info.variant_of is not None and info.variant_of not in METRICS:
        raise U6DError(f"metric {info.name!r}: variant of unknown {info.variant_of!r}")
    METRICS[info.name] = info
    _FUNCTIONS.pop(info.name, None)
    if function is not None:
        _FUNCTIONS[info.name] = function
    return info


def unregister_metric(name: str) -> MetricInfo:
    """Remove a metric from the catalogue (the inverse of :func:`register_metric`).

    Returns
    -------
    MetricInfo
        The removed entry.

    Examples
    --------
    >>> from u6d_bench.metrics import METRICS, register_metric, unregister_metric
    >>> from dataclasses import replace
    >>> _ = register_metric(replace(METRICS["add"], name="add_copy", display="ADD-COPY",
    ...                             default=False, leaderboard=None))
    >>> "add_copy" in METRICS, unregister_metric("add_copy").display, "add_copy" in METRICS
    (True, 'ADD-COPY', False)
    """
    if name not in METRICS:
        raise U6DError(f"unknown metric {name!r}")
    _FUNCTIONS.pop(name, None)
    return METRICS.pop(name)


def get_metric(name: str):
    """(MetricInfo, callable with the registry's options bound) for a metric name.

    Examples
    --------
    >>> import numpy as np
    >>> from u6d_bench.metrics import get_metric
    >>> info, fn = get_metric("add_s")
    >>> info.unit
    'm'
    >>> fn(np.eye(3)[None], np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 3)), np.ones((4, 3)))
    array([0.])
    """
    import functools
    import importlib

    if name not in METRICS:
        raise U6DError(
            f"unknown metric {name!r}",
            hint=f"choose from {', '.join(sorted(METRICS))}.",
        )
    info = METRICS[name]
    fn = _FUNCTIONS.get(name)
    if fn is None:
        mod, attr = info.function.split(":")
        fn = getattr(importlib.import_module(mod), attr)
    return info, (functools.partial(fn, **info.options) if info.options else fn)


def metric_key(name: str) -> str:
    """Registry key of a metric given by any of its spellings (display name, alias, key).

    Examples
    --------
    >>> from u6d_bench.metrics.registry import metric_key
    >>> metric_key("ADD-S"), metric_key("adi"), metric_key("adds"), metric_key("iadd")
    ('add_s', 'add_s', 'add_s', 'iadd')
    """
    key = ALIASES.get(_norm(name), name.strip().lower())
    if key not in METRICS:
        known = ", ".join(list(DISPLAY.values()) + [k for k in METRICS if k not in DISPLAY])
        raise U6DError(f"unknown metric {name!r}", hint=f"choose from {known}.")
    return key


def display_name(key: str) -> str:
    """The name of a metric in ``scores.json`` and reports (``add_s`` -> ``ADD-S``)."""
    info = METRICS.get(key)
    return info.display if info is not None else key.upper().replace("_", "-")


def default_metrics() -> tuple[str, ...]:
    """Display names of the metrics evaluated when none are asked for."""
    return tuple(i.display for i in METRICS.values() if i.default)


#: The default metrics when this module was imported (``default_metrics()`` follows
#: later registrations).
DEFAULT_METRICS = default_metrics()


def headline_metrics() -> dict[str, MetricInfo]:
    """Leaderboard key -> MetricInfo of the metrics that can head a leaderboard, in
    column order (IADD, ADD, ADD-S, ACPD, then any registered)."""
    heads = [i for i in METRICS.values() if i.leaderboard]
    heads.sort(key=lambda i: i.leaderboard_order)  # stable: ties keep catalogue order
    return {i.leaderboard: i for i in heads if i.leaderboard}


def call_metric(info: MetricInfo, fn: Callable, R_e, t_e, R_g, t_g, points, spec=None,
                K=None, continuous_steps: int | None = None):
    """Call a metric function the way its catalogue entry says (arguments by name).

    Parameters
    ----------
    info : MetricInfo
    fn : callable
        The function, options bound (:func:`get_metric`).
    R_e, t_e, R_g, t_g : (B, 3, 3), (B, 3)
        Estimated and GT poses, metres.
    points : (N, 3) float
        Evaluation points, metres, model frame.
    spec : SymmetrySpec, optional
    K : (3, 3) or (B, 3, 3), optional
        Camera matrix (pixels).
    continuous_steps : int, optional
        Passed to metrics that take it (``info.continuous_steps``) when given.

    Returns
    -------
    (B,) errors in ``info.unit``.
    """
    given = {"R_e": R_e, "t_e": t_e, "R_g": R_g, "t_g": t_g, "points": points,
             "spec": spec, "K": K}
    kw = {"continuous_steps": continuous_steps} if (
        info.continuous_steps and continuous_steps) else {}
    return fn(*(given[a] for a in info.args), **kw)


def catalogue_markdown() -> str:
    """The catalogue as the Markdown table in ``docs/metrics.md`` (between the
    ``generated:metric-catalogue`` markers; ``benchmarks/make_metric_table.py``
    rewrites it)."""
    def cases(i: MetricInfo) -> str:
        exact = ", ".join(str(c) for c in i.cases)
        return exact + (" (others skipped unless `continuous_steps`)"
                        if i.other_cases == "skip" else "")

    rows = ["| key | name (spellings) | unit | AUC | cases honoured | arguments | "
            "default | leaderboard | note |", "|---|---|---|---|---|---|---|---|---|"]
    for k, i in METRICS.items():
        names = ", ".join([i.display, *i.aliases])
        args = ", ".join(i.args) + (", continuous_steps" if i.continuous_steps else "")
        opts = ", ".join(f"{a}={v!r}" for a, v in i.options.items())
        fn = i.function.split(":")[-1] + (f"({opts})" if opts else "")
        rows.append(
            f"| `{k}` | {names} | {i.unit} | {'yes' if i.auc else 'no'} | {cases(i)} | "
            f"`{fn}`: {args} | {'yes' if i.default else ''} | "
            f"{'`' + i.leaderboard + '`' if i.leaderboard else ''} | {i.note} |")
    return "\n".join(rows)


BEGIN = "<!-- BEGIN generated:metric-catalogue -->"
END = "<!-- END generated:metric-catalogue -->"


def replace_docs_table(doc: str, table: str | None = None) -> str:
    """``doc`` (the text of docs/metrics.md) with the generated block replaced by
    ``table`` (default: :func:`catalogue_markdown`)."""
    head, sep, rest = doc.partition(BEGIN)
    _, sep2, tail = rest.partition(END)
    if not sep or not sep2:
        raise U6DError(f"the docs have no {BEGIN} ... {END} block")
    return f"{head}{BEGIN}\n{catalogue_markdown() if table is None else table}\n{END}{tail}"

