"""Shared helpers of the leaderboard tests: a tiny bundle, result CSVs, a PostgreSQL cluster,
live server/worker processes."""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


# ------------------------------------------------------------------ a store
def open_store(st, bundle_path: Path, teams=(), **engine_kw):
    """The database of settings ``st``, migrated, with ``bundle_path``'s split (no daily
    quota to speak of: 10^6) and one team per name in ``teams``.

    Returns
    -------
    (engine, sessionmaker, tokens)  (one token per team, in order)
    """
    from u6d_bench.leaderboard import migrate
    from u6d_bench.leaderboard.storage import make_engine, make_sessionmaker
    from u6d_bench.leaderboard.storage import repository as repo

    engine = make_engine(st.database_url, **engine_kw)
    migrate.upgrade(engine, lock_dir=st.data_dir)
    sm = make_sessionmaker(engine)
    with sm() as s:
        repo.add_split(s, st.bundle_dir, bundle_path).quota_per_day = 10**6
        tokens = [repo.create_team(s, name)[1] for name in teams]
        s.commit()
    return engine, sm, tokens


# ------------------------------------------------------------------ tiny bundle
def make_bundle(path: Path, split: str = "tiny", seed: int = 0,
                absent: tuple = ()) -> Path:
    """A bundle of two generated meshes (a box, a cylinder with its continuous symmetry)
    seen in 2 scenes x 2 images: 8 GT instances, less the ``(scene, image, object)`` keys
    in ``absent`` (an image without that object)."""
    import trimesh

    from u6d_bench.datasets.bundle import write_bundle
    from u6d_bench.geometry.transforms import random_rotations
    from u6d_bench.records import GTTable, ImageTable, ObjectModel
    from u6d_bench.symmetry.spec import SymmetrySpec

    box = trimesh.creation.box(extents=(0.08, 0.05, 0.03))
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64)
    objects = {}
    for oid, (name, mesh, spec) in enumerate(
        [("box", box, SymmetrySpec.none()),
         ("cylinder", cyl, SymmetrySpec.continuous((0.0, 0.0, 1.0)))], start=1
    ):
        pts, _ = trimesh.sample.sample_surface(mesh, 300, seed=oid)
        v = mesh.vertices
        diam = float(np.max(np.linalg.norm(v[:, None] - v[None], axis=-1)))
        objects[oid] = ObjectModel(
            obj_id=oid, name=name, spec=spec, points=np.asarray(pts, dtype=np.float64),
            diameter_m=diam, box_diagonal_m=float(np.linalg.norm(np.ptp(v, axis=0))),
        )
    rng = np.random.default_rng(seed)
    keys = [(s, i, o) for s in (1, 2) for i in (0, 1) for o in (1, 2)
            if (s, i, o) not in absent]
    n = len(keys)
    gt = GTTable(
        scene_id=np.array([k[0] for k in keys], dtype=np.int64),
        im_id=np.array([k[1] for k in keys], dtype=np.int64),
        obj_id=np.array([k[2] for k in keys], dtype=np.int64),
        R=np.asarray(random_rotations(n, rng) if _takes_rng() else random_rotations(n),
                     dtype=np.float64),
        t_m=np.column_stack([rng.uniform(-0.1, 0.1, n), rng.uniform(-0.1, 0.1, n),
                             rng.uniform(0.5, 0.9, n)]),
        visib_fract=np.ones(n),
    )
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    img = [(s, i) for s in (1, 2) for i in (0, 1)]
    images = ImageTable(
        scene_id=np.array([k[0] for k in img], dtype=np.int64),
        im_id=np.array([k[1] for k in img], dtype=np.int64),
        K=np.repeat(K[None], len(img), axis=0), width=np.full(len(img), 640, dtype=np.int64),
        height=np.full(len(img), 480, dtype=np.int64),
    )
    return write_bundle(path, objects=objects, gt=gt, images=images,
                        manifest={"split": split, "source": "synthetic", "camera": "test"})


def _takes_rng() -> bool:
    import inspect

    from u6d_bench.geometry.transforms import random_rotations

    params = list(inspect.signature(random_rotations).parameters)
    return len(params) >= 2


def results_csv(bundle, path: Path, *, noise_mm: float = 0.0, seed: int = 0,
                drop: int = 0, gz: bool = False) -> Path:
    """The bundle's GT written as a BOP19 result file, translated by ``noise_mm`` (random
    directions, fixed seed); the first ``drop`` instances left out."""
    import gzip

    rng = np.random.default_rng(seed)
    gt = bundle.gt
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for k in range(drop, len(gt)):
        d = rng.normal(size=3)
        t = gt.t_m[k] * 1000.0 + noise_mm * d / np.linalg.norm(d)
        R = " ".join(f"{v:.9f}" for v in gt.R[k].reshape(-1))
        lines.append(f"{gt.scene_id[k]},{gt.im_id[k]},{gt.obj_id[k]},0.9,{R},"
                     f"{' '.join(f'{v:.6f}' for v in t)},0.1")
    data = ("\n".join(lines) + "\n").encode()
    if gz:
        data = gzip.compress(data, mtime=0)
    path.write_bytes(data)
    return path


# ------------------------------------------------------------------- PostgreSQL
def find_pg_bin(name: str) -> str | None:
    hit = shutil.which(name)
    if hit:
        return hit
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return found[-1] if found else None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresCluster:
    """A throwaway PostgreSQL cluster on loopback in a temporary directory.

    As root, the server runs as the ``postgres`` user (initdb refuses root) via runuser.
    """

    def __init__(self) -> None:
        self.initdb = find_pg_bin("initdb")
        self.pg_ctl = find_pg_bin("pg_ctl")
        if not (self.initdb and self.pg_ctl):
            raise FileNotFoundError("initdb/pg_ctl not found (apt-get install -y postgresql)")
        self.dir = Path(tempfile.mkdtemp(prefix="u6d-pg-"))
        self.port = free_port()
        self.user = "u6d"
        self.prefix: list[str] = []
        if os.geteuid() == 0:
            import pwd

            pw = pwd.getpwnam("postgres")  # KeyError: no such user
            os.chown(self.dir, pw.pw_uid, pw.pw_gid)
            self.prefix = ["runuser", "-u", "postgres", "--"]

    def _run(self, *args, check=True, timeout=60):
        return subprocess.run([*self.prefix, *args], check=check, capture_output=True,
                              text=True, timeout=timeout, cwd=self.dir)

    def start(self) -> PostgresCluster:
        data = self.dir / "data"
        self._run(self.initdb, "-D", str(data), "-U", self.user, "-A", "trust", "-E", "UTF8",
                  "--no-sync")
        self.start_server()
        return self

    def stop_server(self) -> None:
        """Stop the server (fast shutdown: sessions are cut), keeping its data."""
        self._run(self.pg_ctl, "-D", str(self.dir / "data"), "-m", "fast", "-w", "-t", "60",
                  "stop")

    def start_server(self) -> None:
        """Start the server again after :meth:`stop_server` (same port, same data)."""
        opts = (f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1 -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off -c max_connections=200")
        self._run(self.pg_ctl, "-D", str(self.dir / "data"), "-o", opts, "-l",
                  str(self.dir / "log"), "-w", "-t", "60", "start")

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self._run(self.pg_ctl, "-D", str(self.dir / "data"), "-m", "immediate", "-w",
                      "stop", check=False)
        shutil.rmtree(self.dir, ignore_errors=True)

    def url(self, db: str = "postgres") -> str:
        return f"postgresql+psycopg://{self.user}@127.0.0.1:{self.port}/{db}"

    def create_database(self, name: str) -> str:
        import psycopg

        with psycopg.connect(f"host=127.0.0.1 port={self.port} user={self.user} "
                             "dbname=postgres", autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)


# --------------------------------------------------------------- live processes
def env_for_subprocess() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(HERE), env.get("PYTHONPATH", "")])
    env.pop("U6D_LEADERBOARD_SECRET", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "u6d_bench.cli.leaderboard", *args]


class Proc:
    def __init__(self, args: list[str], log: Path, env: dict | None = None) -> None:
        self.log = log
        self._f = open(log, "wb")
        self.p = subprocess.Popen(args, stdout=self._f, stderr=subprocess.STDOUT,
                                  env={**env_for_subprocess(), **(env or {})}, cwd=REPO,
                                  start_new_session=True)

    def kill(self, sig=signal.SIGKILL) -> None:
        if self.p.poll() is None:
            os.kill(self.p.pid, sig)
            self.p.wait(30)
        self._f.close()

    def stop(self) -> None:
        self.kill(signal.SIGTERM)

    def text(self) -> str:
        return self.log.read_text(errors="replace")


def start_server(data: Path, db: str | None, log: Path,
                 extra: tuple[str, ...] = ()) -> tuple[Proc, str]:
    import httpx

    port = free_port()
    args = cli("serve", "--data", str(data), "--port", str(port), *extra)
    if db:
        args += ["--db", db]
    proc = Proc(args, log)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if proc.p.poll() is not None:
            raise RuntimeError(f"server exited:\n{proc.text()}")
        try:
            if httpx.get(base + "/healthz", timeout=1).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    proc.kill()
    raise RuntimeError(f"server did not start:\n{proc.text()}")


def start_worker(data: Path, db: str | None, log: Path, *extra: str,
                 env: dict | None = None) -> Proc:
    args = cli("worker", "--data", str(data), "--poll", "0.1", "-v", *extra)
    if db:
        args += ["--db", db]
    return Proc(args, log, env)


def wait_for(pred, timeout: float = 60.0, every: float = 0.1, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(every)
    raise AssertionError(f"timed out waiting for {what}")


# ------------------------------------------------------------------ route table
def app_routes(app) -> list[tuple[str, object]]:
    """``[(path, route)]`` of every route of a FastAPI app, those of included routers too.

    FastAPI 0.16x keeps an included router as one ``_IncludedRouter`` entry of
    ``app.routes`` (no ``path``, no ``methods``): a loop over ``app.routes`` alone sees
    only ``/openapi.json`` and the static mount. ``fastapi.routing.iter_route_contexts``
    expands them; older versions list the routes themselves.
    """
    try:
        from fastapi.routing import iter_route_contexts
    except ImportError:
        return [(r.path, r) for r in app.routes]
    out = []
    for rc in iter_route_contexts(app.routes):
        route = rc.original_route
        out.append((rc.path or getattr(route, "path", ""), route))
    assert len(out) > 5, f"the route table looks empty: {out}"
    return out


# ---------------------------------------------------------- hidden-GT probes (issue 23, H1)
def probe_csv(path: Path, key, R, t_mm) -> Path:
    """A one-row result CSV: estimate (R, t_mm) for GT instance ``key`` (scene, im, obj)."""
    s_, i_, o_ = key
    r = " ".join(f"{v:.12f}" for v in np.asarray(R).reshape(-1))
    path.write_text("scene_id,im_id,obj_id,score,R,t,time\n"
                    f"{s_},{i_},{o_},0.9,{r},{' '.join(f'{v:.6f}' for v in t_mm)},0.1\n")
    return path


def trilaterate(centres: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """The point at distances ``dist`` from 4 ``centres`` (linear least squares)."""
    a = 2 * (centres[1:] - centres[0])
    b = (dist[0] ** 2 - dist[1:] ** 2 + (centres[1:] ** 2).sum(1)
         - (centres[0] ** 2).sum())
    return np.linalg.lstsq(a, b, rcond=None)[0]
