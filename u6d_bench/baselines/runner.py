"""Run an estimator over the frames of a split and write the result CSV, resumably.

:func:`plan_tasks` turns a bundle (which images, which objects in each) and a dataset
loader (where the images are) into :class:`FrameTask` s; :func:`run_predictions` runs
them in this process, in ``workers`` local processes, or on a Dask cluster, and is the
only writer of the result file: each image's rows are appended whole and flushed, then
the image is recorded in a progress file beside it (``<output>.progress``). A rerun
cuts off anything written after the last recorded image (a crash mid-image), skips the
recorded ones, and refuses to continue a file made with other options unless
``overwrite``. Estimates are seeded per frame, so the output is the same whatever the
number of workers.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from u6d_bench.baselines.base import Estimator
from u6d_bench.baselines.registry import load_estimator
from u6d_bench.errors import U6DError
from u6d_bench.files import fsync_path, require_dir
from u6d_bench.records import Estimate, Frame, ObjectModel

PROGRESS_SUFFIX = ".progress"
PROGRESS_FORMAT = "u6d-predict-progress"


@dataclass(frozen=True, eq=False)
class FrameTask:
    """One image to process: the frame, the objects to find, and where their masks are.

    ``instances``: (obj_id, index of the instance in the dataset's GT order) for mask
    reading (BOP masks are per instance); empty when masks are not wanted.
    """

    frame: Frame
    obj_ids: tuple[int, ...]
    instances: tuple[tuple[int, int], ...] = ()

    @property
    def key(self) -> tuple[int, int]:
        return int(self.frame.scene_id), int(self.frame.im_id)


@dataclass(frozen=True)
class RunSpec:
    """What defines a run's output: method, seed, options, and the bundle it targets."""

    method: str
    seed: int = 0
    options: Mapping[str, Any] = field(default_factory=dict)
    bundle_sha256: str = ""
    masks: bool = False
    #: also collect the estimator's 2D stage (``--masks-out``; not part of the fingerprint:
    #: it changes no estimate)
    segments: bool = False

    def fingerprint(self, estimator: Estimator) -> dict[str, Any]:
        d = estimator.describe()
        return {
            "method": self.method,
            "seed": self.seed,
            "options": json.loads(json.dumps(d["options"], default=str)),
            "bundle_sha256": self.bundle_sha256,
            "masks": self.masks,
        }


@dataclass(frozen=True)
class RunSummary:
    """What :func:`run_predictions` did: image counts, rows, per-image seconds."""

    output: Path
    images_total: int
    images_run: int
    images_skipped: int
    rows_written: int
    seconds_per_image: float  # mean over the images run now (NaN if none)


def plan_tasks(bundle, dataset, *, masks: bool = False, limit: int | None = None):
    """The bundle's images that have GT, located in ``dataset``, in the bundle's order.

    Parameters
    ----------
    bundle : Bundle
        Defines the split: its images and, per image, the objects to find (its GT).
    dataset : Dataset
        A loader of the same split (gives image paths and intrinsics).
    masks : bool
        Record instance indices so that workers can read the masks.
    limit : int, optional
        Only the first ``limit`` images.

    Raises
    ------
    U6DError
        Images of the bundle that the loader does not have (wrong root, camera or split).
    """
    gt_keys = np.stack([bundle.gt.scene_id, bundle.gt.im_id], 1).tolist()
    targets: dict[tuple[int, int], list[int]] = {}
    for (s, i), o in zip(gt_keys, bundle.gt.obj_id.tolist()):
        targets.setdefault((s, i), []).append(int(o))
    order = [
        (int(s), int(i))
        for s, i in zip(bundle.images.scene_id.tolist(), bundle.images.im_id.tolist())
        if (int(s), int(i)) in targets
    ]
    if limit is not None:
        order = order[: max(int(limit), 0)]
    wanted = set(order)
    frames: dict[tuple[int, int], Frame] = {}
    for fr in dataset.frames():
        k = (int(fr.scene_id), int(fr.im_id))
        if k in wanted:
            frames[k] = fr
            if len(frames) == len(wanted):
                break
    missing = [k for k in order if k not in frames]
    if missing:
        s, i = missing[0]
        raise U6DError(
            f"{len(missing)} image(s) of split {bundle.split!r} are not in the dataset at "
            f"{dataset.root} (first: scene {s}, image {i})",
            hint="give the root, --dataset kind and camera the bundle was built from",
        )
    tasks = []
    for k in order:
        fr = frames[k]
        inst: tuple[tuple[int, int], ...] = ()
        if masks:
            inst = tuple((int(g.obj_id), j) for j, g in enumerate(dataset.gt(fr)))
        tasks.append(FrameTask(fr, tuple(dict.fromkeys(targets[k])), inst))
    return tasks


def merge_objects(
    bundle_objects: Mapping[int, ObjectModel], dataset_objects: Mapping[int, ObjectModel]
) -> dict[int, ObjectModel]:
    """The bundle's objects (points, specs, sizes) with the dataset's mesh paths."""
    out = {}
    for k, obj in bundle_objects.items():
        src = dataset_objects.get(k)
        if src is not None and src.mesh_path is not None:
            obj = dataclasses.replace(obj, mesh_path=src.mesh_path, units=src.units)
        elif obj.mesh_path is not None and not Path(obj.mesh_path).is_absolute():
            obj = dataclasses.replace(obj, mesh_path=None)  # relative to an unknown root
        out[int(k)] = obj
    return out


# ----------------------------------------------------------------------------- one frame


def run_task(
    estimator: Estimator, task: FrameTask, segments: bool = False
) -> tuple[tuple[int, int], list[Estimate], float, list[dict]]:
    """Read one image, estimate, and stamp every row with the image's time.

    Returns
    -------
    (scene_id, im_id), the estimates (``time_s`` set), seconds taken: reading the images
    and the estimator's call (not its setup), and with ``segments`` the estimator's 2D
    stage as BOP COCO result records (else ``[]``).
    """
    from u6d_bench.datasets.images import read_depth_m, read_mask, read_rgb

    fr = task.frame
    start = time.perf_counter()
    # colour is optional (depth-only layouts, test trees): None when the file is absent
    rgb = read_rgb(fr) if fr.rgb_path is not None and Path(fr.rgb_path).is_file() else None
    depth = read_depth_m(fr)
    masks = None
    if task.instances:
        masks = {}
        for obj_id, j in task.instances:
            if obj_id in task.obj_ids and obj_id not in masks:
                masks[obj_id] = read_mask(fr, obj_id, instance=j)
    estimates = estimator.estimate(fr, rgb, depth, list(task.obj_ids), masks)
    elapsed = time.perf_counter() - start
    records: list[dict] = []
    if segments:
        from u6d_bench.baselines.segments import coco_records

        records = coco_records(fr.scene_id, fr.im_id, estimator.segments(), elapsed)
    return task.key, _checked(estimator, task, estimates, elapsed), elapsed, records


def _checked(estimator, task, estimates, elapsed) -> list[Estimate]:
    out = []
    where = f"method '{estimator.name}' on scene {task.key[0]} image {task.key[1]}"
    for e in estimates or []:
        if not isinstance(e, Estimate):
            raise U6DError(f"{where} returned a {type(e).__name__}, not an Estimate")
        if (int(e.scene_id), int(e.im_id)) != task.key:
            raise U6DError(f"{where} returned an estimate for scene {e.scene_id} image {e.im_id}")
        R = np.asarray(e.R, dtype=np.float64).reshape(3, 3)
        t = np.asarray(e.t_m, dtype=np.float64).reshape(3)
        if not (np.isfinite(R).all() and np.isfinite(t).all() and np.isfinite(e.score)):
            raise U6DError(f"{where} returned a NaN/inf pose for object {e.obj_id}")
        out.append(dataclasses.replace(e, R=R, t_m=t, score=float(e.score), time_s=elapsed))
    return out


# ----------------------------------------------------------------------------- executors

_WORKER: dict[str, Any] = {}


def _worker_estimator(spec: RunSpec, objects: Mapping[int, ObjectModel]) -> Estimator:
    """The set-up estimator of this process (made once per process and run)."""
    key = json.dumps([spec.method, spec.seed, dict(spec.options)], sort_keys=True, default=str)
    est = _WORKER.get(key)
    if est is None:
        est = load_estimator(spec.method, seed=spec.seed, **dict(spec.options))
        est.setup(objects)
        _WORKER.clear()
        _WORKER[key] = est
    return est


def _pool_init(spec: RunSpec, objects: Mapping[int, ObjectModel]) -> None:
    _worker_estimator(spec, objects)


def _pool_run(spec: RunSpec, task: FrameTask):
    return run_task(_worker_estimator(spec, {}), task, spec.segments)


def _dask_run(spec: RunSpec, objects, task: FrameTask):
    return run_task(_worker_estimator(spec, objects), task, spec.segments)


def _ordered(submit: Callable[[FrameTask], Any], result: Callable[[Any], Any], tasks, window):
    """Results in task order while at most ``window`` tasks are in flight."""
    pending: deque = deque()
    it = iter(tasks)
    for task in it:
        pending.append(submit(task))
        if len(pending) >= window:
            break
    while pending:
        fut = pending.popleft()
        for task in it:
            pending.append(submit(task))
            break
        yield result(fut)


def _results(
    spec: RunSpec,
    estimator: Estimator,
    objects: Mapping[int, ObjectModel],
    tasks: Sequence[FrameTask],
    workers: int,
    scheduler: str | None,
) -> Iterator[tuple[tuple[int, int], list[Estimate], float, list[dict]]]:
    if scheduler:
        try:
            from distributed import Client
        except ImportError as e:
            raise U6DError(
                f"--scheduler needs dask.distributed ({e})", hint="pip install 'u6d-bench[dask]'"
            ) from None
        try:
            client = Client(scheduler, timeout=30)
        except (OSError, TimeoutError, ValueError) as e:
            raise U6DError(
                f"cannot reach the Dask scheduler at {scheduler}: {e}",
                hint="start one (dask scheduler; dask worker ADDRESS) or check the address",
            ) from None
        try:
            obj_future = client.scatter(dict(objects), broadcast=True)
            n = max(len(client.scheduler_info().get("workers", {})), 1)
            yield from _ordered(
                lambda t: client.submit(_dask_run, spec, obj_future, t, pure=False),
                lambda f: f.result(),
                tasks,
                window=4 * n,
            )
        finally:
            client.close()
    elif workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        # spawn: a fresh interpreter per worker (fork copies BLAS threads and locks)
        pool = ProcessPoolExecutor(
            workers,
            mp_context=mp.get_context("spawn"),
            initializer=_pool_init,
            initargs=(spec, dict(objects)),
        )
        try:
            yield from _ordered(
                lambda t: pool.submit(_pool_run, spec, t),
                lambda f: f.result(),
                tasks,
                window=2 * workers,
            )
        finally:  # on Ctrl-C or an error: drop the queued frames, do not wait for them
            pool.shutdown(wait=True, cancel_futures=True)
    else:
        for task in tasks:
            yield run_task(estimator, task, spec.segments)


# ----------------------------------------------------------------------------- resume


def progress_path(output: str | Path) -> Path:
    output = Path(output)
    return output.with_name(output.name + PROGRESS_SUFFIX)


def _read_progress(path: Path, output: Path) -> tuple[dict, dict[tuple[int, int], int], int]:
    """(run fingerprint, {image: rows}, CSV size after the last recorded image)."""
    lines = path.read_bytes().split(b"\n")
    try:
        head = json.loads(lines[0])
        if head.get("format") != PROGRESS_FORMAT:
            raise ValueError("not a progress file")
    except (ValueError, IndexError):
        raise U6DError(
            "is not a u6d-predict progress file",
            path=path,
            hint="delete it and the result file, or rerun with --overwrite",
        ) from None
    done: dict[tuple[int, int], int] = {}
    size = int(head.get("size", 0))
    for raw in lines[1:]:
        try:
            rec = json.loads(raw)
        except ValueError:
            break  # a record cut off by a crash: the image did not finish
        done[(int(rec["scene_id"]), int(rec["im_id"]))] = int(rec["rows"])
        size = int(rec["size"])
    return head["run"], done, size


def setting_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """``key: was X, now Y`` for each setting that differs; estimator options are compared
    one by one (``options.voxel_m: ...``), so only the keys that differ are named."""
    out = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if a == b:
            continue
        if k == "options" and isinstance(a, Mapping) and isinstance(b, Mapping):
            for o in sorted(set(a) | set(b)):
                if a.get(o) != b.get(o):
                    out.append(f"options.{o}: was {a.get(o)!r}, now {b.get(o)!r}")
        elif k == "bundle_sha256":
            out.append(f"bundle_sha256: was {str(a)[:12]}..., now {str(b)[:12]}...")
        else:
            out.append(f"{k}: was {a!r}, now {b!r}")
    return out


def saved_images(output: str | Path) -> int:
    """How many images the progress file of ``output`` records as finished (0 if none)."""
    prog = progress_path(output)
    if not prog.is_file():
        return 0
    with open(prog) as f:
        return max(0, sum(1 for line in f if line.strip()) - 1)


def _prepare_output(output: Path, run: dict, overwrite: bool):
    """Open (or resume) the result file and its progress file; return the writer & state."""
    from u6d_bench.results import ResultWriter

    prog = progress_path(output)
    if overwrite or not output.exists():
        output.unlink(missing_ok=True)
        prog.unlink(missing_ok=True)
        writer = ResultWriter(output, resume=False)
        head = {"format": PROGRESS_FORMAT, "run": run, "size": output.stat().st_size}
        with open(prog, "w") as f:
            f.write(json.dumps(head, sort_keys=True) + "\n")
        return writer, {}
    if not prog.exists():
        raise U6DError(
            "exists and was not written by u6d-predict (no progress file beside it)",
            path=output,
            hint="choose another -o, or pass --overwrite to replace it",
        )
    old_run, done, size = _read_progress(prog, output)
    if old_run != run:
        diff = sorted(k for k in set(old_run) | set(run) if old_run.get(k) != run.get(k))
        raise U6DError(
            f"was made by a run with other settings ({', '.join(diff)} differ: "
            f"{'; '.join(setting_differences(old_run, run))})",
            path=output,
            hint="rerun with the same options, or pass --overwrite to start again",
        )
    actual = output.stat().st_size
    if actual < size:
        raise U6DError(
            f"is shorter ({actual} bytes) than its progress file records ({size} bytes)",
            path=output,
            hint="the file was edited or truncated: pass --overwrite to start again",
        )
    if actual > size:  # rows of an image that did not finish: cut them off
        with open(output, "r+b") as f:
            f.truncate(size)
    writer = ResultWriter(output, resume=True)
    have = {k for k, n in done.items() if n > 0}
    if writer.images != have or writer.rows_written != sum(done.values()):
        raise U6DError(
            "does not match its progress file (rows were added or removed by hand)",
            path=output,
            hint="pass --overwrite to start again",
        )
    return writer, done


def run_predictions(
    method: str,
    objects: Mapping[int, ObjectModel],
    tasks: Sequence[FrameTask],
    output: str | Path,
    *,
    seed: int = 0,
    options: Mapping[str, Any] | None = None,
    bundle_sha256: str = "",
    masks: bool = False,
    workers: int = 1,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    resumed: Callable[[int], None] | None = None,
    masks_out: str | Path | None = None,
) -> RunSummary:
    """Estimate every task's frame and write the result CSV (resumable).

    Parameters
    ----------
    method : str
        A registered estimator name.
    objects : mapping obj_id -> ObjectModel
        Given to ``setup`` once per process.
    tasks : sequence of FrameTask
        From :func:`plan_tasks`, in output order.
    output : path
        The result CSV (``.csv`` or ``.csv.gz``).
    seed, options :
        The estimator's seed and options.
    bundle_sha256 : str
        Recorded so that a rerun against another bundle is refused.
    workers : int
        Local processes (1 = this process).
    scheduler : str, optional
        Address of a Dask scheduler (``tcp://host:8786``); needs ``[dask]``. The data
        root must be readable at the same path on every worker.
    overwrite : bool
        Start the file afresh even if it holds a resumable or different run.
    progress : callable, optional
        Called with the number of images finished (resumed ones first, in one call,
        unless ``resumed`` is given).
    resumed : callable, optional
        Called once with the number of images a resumed run skips (before any work).
    masks_out : path, optional
        Also write the estimator's 2D stage (its :meth:`~Estimator.segments`) as a BOP
        COCO result JSON, scored by ``u6d-eval --coco segm``. Each image's records are
        kept in ``<masks_out>.partial`` as they come (so a resumed run keeps them; the
        log stays, as the progress file does) and the JSON is written when the run ends.

    Returns
    -------
    RunSummary
    """
    output = Path(output)
    require_dir(output.parent, hint="create it")
    if workers < 1:
        raise U6DError(f"--workers must be >= 1, got {workers}")
    spec = RunSpec(method, int(seed), dict(options or {}), bundle_sha256, bool(masks),
                   segments=masks_out is not None)
    estimator = load_estimator(method, seed=spec.seed, **dict(spec.options))
    run = spec.fingerprint(estimator)
    writer, done = _prepare_output(output, run, overwrite)
    todo = [t for t in tasks if t.key not in done]
    skipped = len(tasks) - len(todo)
    seg_log = None
    if masks_out is not None:
        from u6d_bench.baselines.segments import open_partial

        seg_log = open_partial(Path(masks_out), {t.key for t in tasks if t.key in done},
                               overwrite=overwrite)
    if resumed:
        resumed(skipped)
    elif progress and skipped:
        progress(skipped)
    if todo and workers <= 1 and not scheduler:
        estimator.setup(objects)
    times, rows = [], 0
    prog = progress_path(output)
    with writer, open(prog, "a") as plog:
        for key, estimates, seconds, records in _results(spec, estimator, objects, todo,
                                                         workers, scheduler):
            if seg_log is not None:  # before the CSV row: a saved image always has its masks
                seg_log.write(json.dumps({"image": list(key), "records": records}) + "\n")
                seg_log.flush()
            n = writer.write_image(estimates)
            _fsync(output)
            rows += n
            times.append(seconds)
            rec = {"scene_id": key[0], "im_id": key[1], "rows": n, "size": output.stat().st_size}
            plog.write(json.dumps(rec) + "\n")
            plog.flush()
            if progress:
                progress(1)
    if seg_log is not None:
        from u6d_bench.baselines.segments import finish_partial

        seg_log.close()
        finish_partial(Path(masks_out), {t.key for t in tasks})
    return RunSummary(
        output=output,
        images_total=len(tasks),
        images_run=len(todo),
        images_skipped=skipped,
        rows_written=rows,
        seconds_per_image=float(np.mean(times)) if times else float("nan"),
    )


_fsync = fsync_path  # a module-level name: the resume tests interrupt a run through it
