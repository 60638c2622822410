"""Run the reference BOP toolkit (its own code, in its own interpreter) from tests.

The toolkit pins ``numpy<2`` while u6d-bench needs numpy 2, so it never runs in the
package's environment: each call starts the toolkit's interpreter as a subprocess, hands
it the inputs as an ``.npz`` + JSON pair and reads its outputs back the same way.

Where it is found:

- ``BOP_TOOLKIT_DIR``: the toolkit's folder (default ``../shared/reference/bop_toolkit``
  beside the repository, when it exists);
- ``BOP_TOOLKIT_PYTHON``: an interpreter that can import it (default ``.venv-bop/bin/python``
  in the repository, which ``.ci/run`` makes).

Tests that need it take the ``bop_toolkit`` fixture (``conftest.py``), which skips with the
reason when either is missing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
_DEPS = ("numpy", "scipy", "png", "cv2", "imageio", "yaml")


def toolkit_dir() -> Path | None:
    """The toolkit's folder, or None when it is not there."""
    env = os.environ.get("BOP_TOOLKIT_DIR")
    path = Path(env) if env else REPO.parent / "shared" / "reference" / "bop_toolkit"
    return path if (path / "bop_toolkit_lib" / "pose_error.py").is_file() else None


def toolkit_python() -> str | None:
    """An interpreter for the toolkit, or None."""
    env = os.environ.get("BOP_TOOLKIT_PYTHON")
    if env:
        return env
    default = REPO / ".venv-bop" / "bin" / "python"
    return str(default) if default.exists() else None


def unavailable_reason() -> str | None:
    """Why the toolkit cannot run here (None when it can)."""
    folder = toolkit_dir()
    if folder is None:
        return ("BOP toolkit not found: set BOP_TOOLKIT_DIR to a copy of thodan/bop_toolkit "
                "(.ci/run sets it to ../shared/reference/bop_toolkit)")
    python = toolkit_python()
    if python is None:
        return ("no interpreter for the BOP toolkit: set BOP_TOOLKIT_PYTHON to a venv with "
                "numpy<2 scipy pypng opencv-python-headless imageio pyyaml (.ci/run makes "
                ".venv-bop)")
    probe = subprocess.run([python, "-c", "import " + ", ".join(_DEPS)],
                           capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["?"])[-1]
        return f"BOP toolkit interpreter {python} cannot import its dependencies: {last}"
    return None


_PRELUDE = '''
import json, sys
import numpy as np
sys.path.insert(0, {dir!r})
_z = np.load({npz!r}, allow_pickle=False)
inp = {{k: _z[k] for k in _z.files}}
inp.update(json.load(open({js!r})))
out = {{}}
'''

_EPILOGUE = '''
_arr = {{k: np.asarray(v) for k, v in out.items()}}
np.savez({out!r}, **_arr)
'''


@dataclass(frozen=True)
class Toolkit:
    """Handle on the reference toolkit: its folder and its interpreter."""

    dir: Path
    python: str

    def env(self, **extra: str) -> dict[str, str]:
        """Environment for the toolkit's processes (headless EGL for its vispy renderer)."""
        env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
        env.update({"EGL_PLATFORM": "surfaceless", "PYTHONPATH": str(self.dir),
                    "BOP_NUM_WORKERS": "1"})
        env.update(extra)
        return env

    def call(self, code: str, timeout: float = 600, **inputs) -> dict[str, np.ndarray]:
        """Run ``code`` in the toolkit's interpreter and return what it put in ``out``.

        ``inputs`` become the dict ``inp`` there: numpy arrays travel in an ``.npz``,
        everything else as JSON. ``code`` fills the dict ``out`` with arrays or numbers.
        """
        arrays = {k: np.asarray(v) for k, v in inputs.items() if isinstance(v, np.ndarray)}
        plain = {k: v for k, v in inputs.items() if not isinstance(v, np.ndarray)}
        with tempfile.TemporaryDirectory(prefix="bop-call-") as tmp:
            npz, js, out = (str(Path(tmp) / n) for n in ("in.npz", "in.json", "out.npz"))
            np.savez(npz, **arrays)
            Path(js).write_text(json.dumps(plain))
            script = (_PRELUDE.format(dir=str(self.dir), npz=npz, js=js)
                      + textwrap.dedent(code) + _EPILOGUE.format(out=out))
            proc = subprocess.run([self.python, "-c", script], capture_output=True, text=True,
                                  timeout=timeout, env=self.env())
            if proc.returncode != 0:
                raise RuntimeError(f"BOP toolkit call failed:\n{proc.stderr[-4000:]}")
            with np.load(out, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}

    def run_script(self, name: str, *args: str, timeout: float = 1800,
                   **env: str) -> subprocess.CompletedProcess:
        """Run one of the toolkit's ``scripts/`` (e.g. ``eval_bop19_pose.py``)."""
        proc = subprocess.run([self.python, str(self.dir / "scripts" / name), *args],
                              capture_output=True, text=True, timeout=timeout,
                              env=self.env(**env), cwd=str(self.dir))
        if proc.returncode != 0:
            raise RuntimeError(f"{name} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n"
                               f"{proc.stderr[-4000:]}")
        return proc


def get_toolkit() -> Toolkit | str:
    """A :class:`Toolkit`, or the reason it cannot run."""
    reason = unavailable_reason()
    if reason is not None:
        return reason
    return Toolkit(dir=toolkit_dir(), python=toolkit_python() or sys.executable)
