"""The bridge to the evaluator: validate an upload, score it, read the numbers back.

The leaderboard computes exactly what ``u6d-eval`` computes: it calls
``u6d_bench.results.validate_file`` and ``u6d_bench.evaluation.score_results`` and stores
the latter's dict (the ``scores.json`` content) unchanged. Everything the pages show is
read out of that dict by the functions here.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import tempfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from u6d_bench.errors import U6DError


class _Headline(Mapping):
    """Leaderboard columns: key -> (label, the metric's names in scores.json), read from
    the metric catalogue on each use (``MetricInfo.leaderboard``), so a metric registered
    at run time is a headline choice too; today IADD, ADD, ADD-S, ACPD as iadd, add,
    adds, acpd (keys stored in databases and URLs)."""

    def _build(self) -> dict[str, tuple[str, tuple[str, ...]]]:
        from u6d_bench.metrics.registry import headline_metrics

        return {k: (i.display, (i.display,)) for k, i in headline_metrics().items()}

    def __getitem__(self, key):
        return self._build()[key]

    def __iter__(self):
        return iter(self._build())

    def __len__(self) -> int:
        return len(self._build())

    def __repr__(self) -> str:
        return repr(self._build())


#: leaderboard columns: key -> (label, the metric's name in scores.json)
HEADLINE: Mapping[str, tuple[str, tuple[str, ...]]] = _Headline()
CHUNK = 1 << 20


@dataclass
class Upload:
    """An upload spooled to a temporary CSV, with its content address."""

    path: Path
    sha256: str
    size_bytes: int  # of the CSV (after gunzip)
    compressed: bool


class UploadTooLarge(U6DError):
    pass


GZIP_MAGIC = b"\x1f\x8b"


class Gunzip:
    """Incremental gunzip of every member of a gzip stream, in bounded output chunks.

    ``feed(data)`` yields the inflated bytes ``CHUNK`` at a time (the rest of the input
    waits in ``unconsumed_tail``), so memory stays at a few chunks whatever the
    compression ratio (a gzip bomb costs CPU up to the byte limit, never RAM). Members
    are read one after another as Python's :mod:`gzip` does (``cat a.gz b.gz``, pigz -i,
    bgzip); zero padding after the last member is ignored, anything else is refused.
    """

    def __init__(self, out_chunk: int = CHUNK) -> None:
        self.out_chunk = out_chunk
        self.dec = zlib.decompressobj(16 + zlib.MAX_WBITS)
        self.between = b""  # bytes after a member's end not yet known to start another
        self.members = 0

    def feed(self, data: bytes):
        while True:
            if self.dec is None:
                data = (self.between + data).lstrip(b"\x00")
                self.between = b""
                if len(data) < 2:
                    self.between = data
                    return
                if data[:2] != GZIP_MAGIC:
                    raise U6DError(
                        f"trailing garbage after gzip member {self.members}: the bytes after "
                        "the end of the compressed data are not another gzip member",
                        hint="upload the .csv.gz exactly as gzip wrote it (or the plain .csv)",
                    )
                self.dec = zlib.decompressobj(16 + zlib.MAX_WBITS)
            try:
                out = self.dec.decompress(data, self.out_chunk)
                if out:
                    yield out
                while self.dec.unconsumed_tail and not self.dec.eof:
                    out = self.dec.decompress(self.dec.unconsumed_tail, self.out_chunk)
                    if out:
                        yield out
            except zlib.error as e:
                raise U6DError(f"the gzip stream is corrupt: {e}",
                               hint="re-create the .csv.gz or upload the plain .csv") from None
            if not self.dec.eof:
                return
            self.members += 1
            data = self.dec.unused_data
            self.dec = None
            if not data:
                return

    def finish(self) -> None:
        """Raise if the stream ended inside a member (a cut-off file is an error)."""
        if self.dec is not None or self.between:
            raise U6DError("the gzip file is truncated", hint="upload the complete .csv.gz file")


def spool_upload(stream, tmp_dir: Path, *, max_bytes: int, max_csv_bytes: int,
                 deadline: float | None = None) -> Upload:
    """Copy an uploaded file object to ``tmp_dir`` as CSV, hashing as it goes.

    A gzip stream (by its magic bytes, not by its name) is decompressed on the fly, every
    member of it, in bounded chunks (:class:`Gunzip`); the SHA-256 is of the CSV bytes, so
    the same results gzipped or not are one submission. ``deadline`` (``time.monotonic``)
    bounds the time spent. The file is created 0600 and fsynced before this returns.
    """
    import time

    from u6d_bench.leaderboard.storage.spool import owner_prefix

    tmp_dir.mkdir(parents=True, exist_ok=True)
    # named after this process (storage.spool): a restart deletes a dead one's at once
    fd, name = tempfile.mkstemp(dir=tmp_dir, suffix=".csv",
                                prefix=owner_prefix(tmp_dir))  # mode 0600
    path = Path(name)
    h = hashlib.sha256()
    raw = out = 0
    try:
        with os.fdopen(fd, "wb") as f:
            head = stream.read(2)
            compressed = head == GZIP_MAGIC
            gun = Gunzip() if compressed else None
            chunk = head
            while chunk:
                raw += len(chunk)
                if raw > max_bytes:
                    raise UploadTooLarge(
                        f"upload is larger than the limit of {max_bytes / 1e6:.0f} MB",
                        hint="gzip the CSV (.csv.gz) or ask the operator to raise --max-upload-mb",
                    )
                for data in (gun.feed(chunk) if gun is not None else (chunk,)):
                    out += len(data)
                    if out > max_csv_bytes:
                        raise UploadTooLarge(
                            f"the CSV is larger than the limit of {max_csv_bytes / 1e6:.0f} MB "
                            "after decompression"
                        )
                    if deadline is not None and time.monotonic() > deadline:
                        raise U6DError("the upload took too long to process",
                                       hint="upload a smaller file")
                    h.update(data)
                    f.write(data)
                chunk = stream.read(CHUNK)
            if gun is not None:
                gun.finish()
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return Upload(path=path, sha256=h.hexdigest(), size_bytes=out, compressed=compressed)


@dataclass
class Validation:
    ok: bool
    n_rows: int
    errors: list[dict] = field(default_factory=list)
    warnings: list[dict] = field(default_factory=list)
    text: str = ""
    #: SHA-256 of the parsed rows (:func:`rows_digest`); "" if the file did not parse
    rows_sha256: str = ""


def rows_digest(table) -> str:
    """SHA-256 of a result table's numbers, in file order: the same results written with
    CRLF, a BOM, no header, gzipped (once or twice) or with other spacing are one digest."""
    import numpy as np

    h = hashlib.sha256(b"u6d-rows-v1")
    for name in ("scene_id", "im_id", "obj_id", "score", "R", "t_m", "time_s"):
        a = np.ascontiguousarray(getattr(table, name))
        a = a.astype(np.int64 if a.dtype.kind in "iu" else np.float64, copy=False)
        h.update(name.encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _problem(p) -> dict:
    return {
        k: (None if getattr(p, k, None) is None else _jsonable(getattr(p, k)))
        for k in ("line", "column", "value", "message", "fix", "severity")
    }


def _jsonable(v):
    if isinstance(v, int | float | str | bool):
        return v
    try:
        return int(v)
    except (TypeError, ValueError):
        return str(v)


def validate_upload(path: Path, bundle, *, max_problems: int = 200) -> Validation:
    """``u6d-validate``'s checks on an uploaded CSV against the split's bundle."""
    try:
        from u6d_bench.results import validate_file
    except ImportError as e:
        raise U6DError(f"the results reader is not available: {e}") from None
    from u6d_bench.results.units import KIND as UNITS_KIND

    report = validate_file(path, bundle=bundle)
    table = getattr(report, "table", None)
    errors = list(getattr(report, "errors", []))
    warnings = list(getattr(report, "warnings", []))
    # translations in another unit than mm would score 0 everywhere: u6d-eval refuses
    # them unless --units-ok; the server has no such switch and refuses them
    units = [w for w in warnings if getattr(w, "kind", None) == UNITS_KIND]
    if units:
        errors = units + errors
        warnings = [w for w in warnings if w not in units]
    try:
        text = report.format()
    except Exception:  # noqa: BLE001 - the text is a convenience only
        text = ""
    return Validation(
        ok=bool(report.ok) and not units,
        n_rows=int(getattr(report, "n_rows", 0) or (0 if table is None else len(table))),
        errors=[_problem(p) for p in errors[:max_problems]],
        warnings=[_problem(p) for p in warnings[:max_problems]],
        text=text.replace(str(path), "results.csv"),
        rows_sha256="" if table is None else rows_digest(table),
    )


def default_scorer(results_path: Path, bundle, **options) -> tuple[dict, dict]:
    """``u6d-eval --ci``'s scoring with its defaults: (the ``scores.json`` dict, curves).

    Calls ``u6d_bench.evaluation.evaluate_file`` (what ``score_results`` calls) so that
    the accuracy curves behind the AUCs come out of the same run, then the bootstrap
    (:mod:`u6d_bench.leaderboard.ranking`): the dict has the ``confidence_intervals``
    block ``u6d-eval --ci`` writes, and under ``ranking.REPLICATES_KEY`` the resampled
    headline AUCs, which the worker stores apart from scores.json.
    """
    try:
        from u6d_bench.evaluation.evaluate import evaluate_file
    except ImportError as e:
        raise U6DError(f"the evaluator is not available: {e}") from None
    from u6d_bench.leaderboard import ranking

    ev = evaluate_file(results_path, bundle, **options)  # bop19/bop24 where the split asks
    block, packed = ranking.bootstrap(ev, bundle)
    ev.scores["confidence_intervals"] = block
    scores = dict(ev.scores)
    scores[ranking.REPLICATES_KEY] = packed
    return scores, curves_from_aucs(ev.aucs)


def curves_from_aucs(aucs: dict, n: int = 201) -> dict:
    """``{metric: {"x": [...], "y": [...], "max_threshold": m, "kind": k}}``.

    The pooled accuracy step curve of each metric, sampled at ``n`` evenly spaced
    thresholds over ``[0, max_threshold]`` (the curves of a full split have one step per
    GT instance; 201 samples draw the same picture at a bounded size).
    """
    import numpy as np

    out = {}
    for name, res in aucs.items():
        cx = np.asarray(getattr(res, "curve_x", []), dtype=np.float64)
        cy = np.asarray(getattr(res, "curve_y", []), dtype=np.float64)
        top = float(getattr(res, "max_threshold", 1.0) or 1.0)
        x = np.linspace(0.0, top, n)
        if len(cx) == 0:
            y = np.zeros(n)
        else:
            # accuracy of errors <= x: the last step at or left of x
            i = np.searchsorted(cx, x, side="right") - 1
            y = np.where(i >= 0, cy[np.clip(i, 0, len(cy) - 1)], 0.0)
        y = np.where(np.isfinite(y), y, 0.0)
        out[str(name)] = {"x": [round(float(v), 6) for v in x],
                          "y": [round(float(v), 4) for v in y],
                          "max_threshold": top, "kind": str(getattr(res, "kind", ""))}
    return out


def redact(scores: dict, filename: str) -> dict:
    """The scores with the server's own file paths replaced by plain names."""
    scores = dict(scores)
    for key, name in (("results", filename), ("bundle", None)):
        block = scores.get(key)
        if isinstance(block, dict) and "path" in block:
            block = dict(block)
            block["path"] = name or f"{block.get('split', 'split')}.u6d"
            scores[key] = block
    return scores


def coarsen(scores: dict) -> dict:
    """The scores of a hidden-GT split as they may be shown: see
    :func:`u6d_bench.leaderboard.egress.coarsen` (the one place that coarsens)."""
    from u6d_bench.leaderboard import egress

    return egress.coarsen(scores)


@functools.lru_cache(maxsize=8)
def _load_bundle_cached(path: str, mtime_ns: int):
    from u6d_bench.datasets.bundle import load_bundle

    return load_bundle(path)


def load_bundle(path: Path):
    """A bundle, loaded once per process (keyed by path and modification time)."""
    return _load_bundle_cached(str(path), path.stat().st_mtime_ns)


# ----------------------------------------------------------- reading scores.json
# scores.json (docs/evaluation.md): {"metrics": {"IADD": {"auc_pooled": %, "auc_mean_per_object":
# %, "per_object": {"<obj_id>": {"name", "auc", "gt"}}, ...}, "ADD": ..., "ADD-S": ...}, ...}
def metric_entry(scores: dict, key: str) -> dict | None:
    """The scores.json entry of a headline metric (``iadd``, ``add``, ``adds``, ``acpd``)."""
    block = scores.get("metrics") if isinstance(scores, dict) else None
    if not isinstance(block, dict):
        return None
    for name in HEADLINE[key][1] if key in HEADLINE else (key,):
        if isinstance(block.get(name), dict):
            return block[name]
    return None


def _num(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def pooled_auc(entry: dict | None) -> float | None:
    """Pooled AUC in percent of one metric entry (None if the metric was not computed)."""
    return None if not entry else _num(entry.get("auc_pooled"))


def mean_per_object_auc(entry: dict | None) -> float | None:
    """Unweighted mean of the per-object AUCs, percent."""
    return None if not entry else _num(entry.get("auc_mean_per_object"))


def headline(scores: dict) -> dict[str, float | None]:
    """``{"iadd": %, "add": %, "adds": %, "acpd": %}``, None where not computed."""
    return {k: pooled_auc(metric_entry(scores, k)) for k in HEADLINE}


def per_object(scores: dict, key: str) -> list[dict]:
    """``[{"obj_id", "name", "auc"}]`` of one metric, sorted by object id (``auc`` None
    for an object the metric excludes, e.g. ACPD of an object with a continuous group)."""
    raw = (metric_entry(scores, key) or {}).get("per_object")
    rows = []
    for oid, v in (raw.items() if isinstance(raw, dict) else []):
        try:
            oid = int(oid)
        except (TypeError, ValueError):
            continue
        v = v if isinstance(v, dict) else {"auc": v}
        rows.append({"obj_id": oid, "name": str(v.get("name", "")), "auc": _num(v.get("auc"))})
    return sorted(rows, key=lambda r: r["obj_id"])


def curve(curves: dict | None, key: str) -> tuple[list[float], list[float]] | None:
    """The pooled accuracy curve (x threshold, normalised or m; y accuracy %) of a metric
    from a curves dict (:func:`curves_from_aucs`)."""
    if not curves:
        return None
    names = HEADLINE[key][1] if key in HEADLINE else (key,)
    c = next((curves[n] for n in names if isinstance(curves.get(n), dict)), None)
    if c is None or "x" not in c or "y" not in c:
        return None
    try:
        x = [float(v) for v in c["x"]]
        y = [float(v) for v in c["y"]]
    except (TypeError, ValueError):
        return None
    if len(x) != len(y) or not x:
        return None
    return x, y


def metric_label(key: str) -> str:
    return HEADLINE[key][0] if key in HEADLINE else key.upper().replace("_", "-")
