"""Worst-case overlays (``/submissions/{id}/worst/{k}.png``): rendered in a bounded
executor, without a database connection, and cached on disk.

Each render evaluates the whole submission (to rank its instances by error), so renders
run on ``threads`` threads of their own and at most ``max_pending`` different
submissions wait for one; a request beyond that, or one that waited ``wait_s``, is told
to come back (:class:`Busy`, HTTP 503 with ``Retry-After``) while the render goes on
and lands in the cache. Requests for a submission already being drawn share its render.
The files of a submission are ``<dir>/<id>-*``; :func:`forget` removes them when it is
deleted, and a render that finishes after the delete removes its own.
"""

from __future__ import annotations

import io
import logging
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from u6d_bench.errors import U6DError

log = logging.getLogger("u6d_bench.leaderboard.overlays")

#: worst-case overlays per submission (k < this)
N_WORST = 4


class Busy(Exception):
    """Too many renders waiting, or this one is taking a while: try again later."""

    def __init__(self, retry_after_s: int) -> None:
        super().__init__(f"overlays are being drawn; try again in {retry_after_s} s")
        self.retry_after_s = retry_after_s


class Unavailable(Exception):
    """No such overlay: images or meshes missing, or fewer matched instances than k+1."""


@dataclass(frozen=True)
class OverlayJob:
    """What a render needs, copied out of the database before it starts (no session)."""

    sub_id: int
    sha256: str
    bundle_sha256: str
    scored_at: float
    images_root: Path

    @property
    def stem(self) -> str:
        return f"{self.sub_id}-{self.bundle_sha256[:16]}-{self.scored_at!r}"


def files_of(cache_dir: Path, sub_id: int) -> list[Path]:
    """Every cache file of one submission (PNGs, the done marker, temporary files)."""
    return sorted(Path(cache_dir).glob(f"{int(sub_id)}-*"))


def forget(cache_dir: Path, sub_id: int, keep: str | None = None) -> int:
    """Delete the cache files of submission ``sub_id`` (but those of stem ``keep``);
    returns how many were removed."""
    n = 0
    for f in files_of(cache_dir, sub_id):
        if keep is not None and (f.name.startswith(keep + "-") or f.name == keep + ".done"):
            continue
        try:
            f.unlink()
            n += 1
        except FileNotFoundError:
            pass
    return n


class OverlayRenderer:
    """The bounded executor of overlay renders of one web process.

    Parameters
    ----------
    settings : Settings
        Where the bundles, blobs and cache folder (``<data>/overlays``) are.
    exists : callable
        ``exists(sub_id) -> bool``, asked (with a short session of its own) after a
        render, so that the files of a submission deleted meanwhile do not stay.
    threads : int
        Renders that run at once.
    max_pending : int
        Different submissions waiting for a render at most; beyond, :class:`Busy`.
    wait_s : float
        Seconds a request waits for its render before it gets :class:`Busy`.
    """

    def __init__(self, settings, exists, *, threads: int = 1, max_pending: int = 4,
                 wait_s: float = 20.0) -> None:
        self.settings, self.exists = settings, exists
        self.cache_dir = settings.data_dir / "overlays"
        self.max_pending, self.wait_s = max_pending, wait_s
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="overlay")
        self._lock = threading.Lock()
        self._pending: dict[str, Future] = {}

    def path(self, job: OverlayJob, k: int) -> Path:
        return self.cache_dir / f"{job.stem}-{int(k)}.png"

    def cached(self, job: OverlayJob, k: int) -> bytes | None:
        """The PNG if this scoring's overlays were drawn, else None; raises
        :class:`Unavailable` where fewer than ``k + 1`` instances matched."""
        if not (self.cache_dir / f"{job.stem}.done").exists():
            return None
        try:
            return self.path(job, k).read_bytes()
        except FileNotFoundError:
            raise Unavailable(f"fewer than {k + 1} matched instances") from None

    def submit(self, job: OverlayJob) -> Future:
        """The render of ``job`` (shared with requests already waiting for it); raises
        :class:`Busy` when ``max_pending`` other submissions wait already."""
        with self._lock:
            fut = self._pending.get(job.stem)
            if fut is None:
                if len(self._pending) >= self.max_pending:
                    raise Busy(10)
                fut = self._pool.submit(self._render, job)
                self._pending[job.stem] = fut
                fut.add_done_callback(lambda _f, key=job.stem: self._done(key))
            return fut

    def _done(self, key: str) -> None:
        with self._lock:
            self._pending.pop(key, None)

    def _render(self, job: OverlayJob) -> None:
        """All ``N_WORST`` overlays of one scoring, from one evaluation, to the cache."""
        from PIL import Image

        from u6d_bench.evaluation.vis.worst import worst_estimate_crops
        from u6d_bench.leaderboard import scoring
        from u6d_bench.leaderboard.storage.blobs import BlobStore
        from u6d_bench.results import read_results

        st = self.settings
        bundle = scoring.load_bundle(st.bundle_dir / f"{job.bundle_sha256}.u6d")
        try:
            results = BlobStore(st.blob_dir).verify(job.sha256)  # never draw damaged bytes
            table = read_results(results, bundle=bundle)
            pics = worst_estimate_crops(bundle, table, N_WORST, job.images_root)
        except U6DError as e:  # images or meshes missing under the root; a damaged file
            log.warning("overlays of submission %s: %s", job.sub_id, e)
            raise Unavailable("no overlay: the images are not available") from None
        self.cache_dir.mkdir(mode=0o700, exist_ok=True)
        for j, pic in enumerate(pics):
            buf = io.BytesIO()
            Image.fromarray(pic).save(buf, format="PNG", optimize=True)
            dst = self.path(job, j)
            tmp = dst.with_name(f"{dst.name}.{os.getpid()}.tmp")
            tmp.write_bytes(buf.getvalue())
            tmp.replace(dst)
        (self.cache_dir / f"{job.stem}.done").touch()
        forget(self.cache_dir, job.sub_id, keep=job.stem)  # an older scoring's files
        # written, then asked: a delete that committed before the question is seen here,
        # one after it removes these files itself (service.delete_submission)
        if not self.exists(job.sub_id):
            forget(self.cache_dir, job.sub_id)
            raise Unavailable("the submission was deleted")

    def get(self, job: OverlayJob, k: int) -> bytes:
        """The k-th overlay, drawn if needed (blocking up to ``wait_s``; for threads)."""
        data = self.cached(job, k)
        if data is not None:
            return data
        try:
            self.submit(job).result(timeout=self.wait_s)
        except TimeoutError:
            raise Busy(max(1, int(self.wait_s))) from None
        data = self.cached(job, k)
        if data is None:
            raise Unavailable("no overlay")
        return data

    def shutdown(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
