"""Run the toolkit's own evaluation scripts on a tree the tests make.

The reference copy is never edited: it is copied into a temporary folder and the copy is
patched, for two reasons only:

- ``bop_toolkit_lib/dataset_params.py`` hard-codes each dataset's facts (object ids, scene
  ids, image size); an entry for each test tree is appended (the original functions are
  kept for every other name);
- ``scripts/eval_bop19_pose.py`` always starts with VSD, which needs depth images and the
  renderer; the copy drops that entry (and VSD from the final mean), so the script runs
  MSSD and MSPD exactly as it does otherwise.

The scripts spawn one process per error and per threshold (``subprocess.call``); here
they run in one interpreter instead: ``subprocess.call`` is replaced by running the
same script with ``runpy`` and the same arguments, which keeps the suite fast.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

_DATASET_PATCH = '''

# --- u6d-bench conformance tests: entries for the trees the tests make (appended) ---
import json as _u6d_json

_U6D_DATASETS = _u6d_json.loads(r"""{datasets}""")
_u6d_orig_model_params = get_model_params
_u6d_orig_split_params = get_split_params


def get_model_params(datasets_path, dataset_name, model_type=None):
    if dataset_name not in _U6D_DATASETS:
        return _u6d_orig_model_params(datasets_path, dataset_name, model_type)
    d = _U6D_DATASETS[dataset_name]
    folder = "models" + ("_" + model_type if model_type else "")
    models_path = join(datasets_path, dataset_name, folder)
    return {{"obj_ids": d["obj_ids"], "symmetric_obj_ids": d["symmetric_obj_ids"],
            "model_tpath": join(models_path, "obj_{{obj_id:06d}}.ply"),
            "models_info_path": join(models_path, "models_info.json")}}


def get_split_params(datasets_path, dataset_name, split, split_type=None):
    if dataset_name not in _U6D_DATASETS:
        return _u6d_orig_split_params(datasets_path, dataset_name, split, split_type)
    d = _U6D_DATASETS[dataset_name]
    base = join(datasets_path, dataset_name)
    sp = join(base, split)
    return {{
        "name": dataset_name, "split": split, "split_type": split_type, "base_path": base,
        "split_path": sp, "scene_ids": d["scene_ids"], "im_size": tuple(d["im_size"]),
        "depth_range": None, "azimuth_range": None, "elev_range": None,
        "im_modalities": ["rgb", "depth"], "eval_sensor": None, "eval_modality": None,
        "supported_error_types": ["ad", "add", "adi", "vsd", "mssd", "mspd", "cus", "proj"],
        "rgb_tpath": join(sp, "{{scene_id:06d}}", "rgb", "{{im_id:06d}}.png"),
        "gray_tpath": join(sp, "{{scene_id:06d}}", "gray", "{{im_id:06d}}.png"),
        "depth_tpath": join(sp, "{{scene_id:06d}}", "depth", "{{im_id:06d}}.png"),
        "scene_camera_tpath": join(sp, "{{scene_id:06d}}", "scene_camera.json"),
        "scene_gt_tpath": join(sp, "{{scene_id:06d}}", "scene_gt.json"),
        "scene_gt_info_tpath": join(sp, "{{scene_id:06d}}", "scene_gt_info.json"),
        "scene_gt_coco_tpath": join(sp, "{{scene_id:06d}}", "scene_gt_coco.json"),
        "mask_tpath": join(sp, "{{scene_id:06d}}", "mask", "{{im_id:06d}}_{{gt_id:06d}}.png"),
        "mask_visib_tpath": join(sp, "{{scene_id:06d}}", "mask_visib",
                                 "{{im_id:06d}}_{{gt_id:06d}}.png"),
    }}
'''

_RUNNER = """
import os, runpy, subprocess, sys
sys.path.insert(0, inp["copy"])
for k in list(sys.modules):
    if k.startswith("bop_toolkit_lib"):
        del sys.modules[k]
os.environ["BOP_PATH"] = inp["bop_path"]
os.environ["BOP_NUM_WORKERS"] = "1"

def _in_process(cmd, *a, **k):
    argv = [str(c) for c in cmd[1:]]          # drop the interpreter
    saved = sys.argv
    sys.argv = argv
    try:
        runpy.run_path(argv[0], run_name="__main__")
    except SystemExit as e:
        return int(e.code or 0)
    finally:
        sys.argv = saved
    return 0

subprocess.call = _in_process
script = os.path.join(inp["copy"], "scripts", inp["script"])
rc = _in_process(["python", script, "--result_filenames=" + inp["result"],
                  "--results_path=" + inp["results_path"], "--eval_path=" + inp["eval_path"],
                  "--num_workers=1", "--targets_filename=" + inp["targets"]])
out["rc"] = rc
"""


def toolkit_copy(toolkit_dir: Path, dest: Path, datasets: dict[str, dict]) -> Path:
    """A patched copy of the toolkit (module docstring) with entries for ``datasets``.

    ``datasets``: name -> {obj_ids, symmetric_obj_ids, scene_ids, im_size}.
    """
    copy = dest / "bop_toolkit"
    shutil.copytree(toolkit_dir, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dp = copy / "bop_toolkit_lib" / "dataset_params.py"
    dp.write_text(dp.read_text() + _DATASET_PATCH.format(datasets=json.dumps(datasets)))
    drop_vsd(copy / "scripts" / "eval_bop19_pose.py")
    return copy


def drop_vsd(s19: Path) -> None:
    """Patch eval_bop19_pose.py: no VSD entry, and VSD out of the final mean."""
    text = s19.read_text()
    vsd_entry = (r'        \{\n            "n_top": -1,\n            "type": "vsd",'
                 r'.*?\n        \},\n')
    patched = re.sub(vsd_entry, "", text, count=1, flags=re.S)
    patched = patched.replace('[average_recalls["vsd"], average_recalls["mssd"], '
                              'average_recalls["mspd"]]',
                              '[average_recalls["mssd"], average_recalls["mspd"]]')
    if patched.count('"type": "vsd"') != 0 or patched == text:
        raise RuntimeError("eval_bop19_pose.py changed: the VSD patch no longer applies")
    s19.write_text(patched)


def run_script(bop_toolkit, copy: Path, script: str, *, bop_path: Path, results_path: Path,
               eval_path: Path, result: str, targets: str) -> dict:
    """Run ``scripts/<script>`` of the copy (in one interpreter); return its final scores."""
    out = bop_toolkit.call(_RUNNER, copy=str(copy), bop_path=str(bop_path), script=script,
                           result=result, results_path=str(results_path),
                           eval_path=str(eval_path), targets=targets, timeout=600)
    if int(out["rc"]) != 0:
        raise RuntimeError(f"{script} exited with {int(out['rc'])}")
    name = Path(result).name.split(".")[0]
    final = "scores_bop19.json" if "bop19" in script else "scores_bop24.json"
    return json.loads((eval_path / name / final).read_text())


def threshold_scores(eval_path: Path, result: str, error_sign: str) -> dict[str, dict]:
    """Every per-threshold scores file of one error folder: score signature -> content."""
    name = Path(result).name.split(".")[0]
    folder = eval_path / name / error_sign
    return {p.stem[len("scores_"):]: json.loads(p.read_text())
            for p in sorted(folder.glob("scores_th=*.json"))}
