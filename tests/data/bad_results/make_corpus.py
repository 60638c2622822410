"""Regenerate the malformed result files of this folder and EXPECTED.json.

Run from the repository root: ``python tests/data/bad_results/make_corpus.py``. Each file
is a valid LM-O result file (scene 2, images 3 and 8, objects 1 and 11, GT poses from
``tests/data/evaluation/scene_gt.json``, rotations orthonormalised: LM-O's own are off by
~3e-4, which the validator accepts with a warning, see ``lmo_gt_rotations.csv``) with one
thing broken; EXPECTED.json names the
finding it must produce (kind, line, severity, a piece of the message) and whether the
file is accepted (no errors). ``bundle: true`` entries are checked against the LM-O test
bundle (ids in the split).
"""

from __future__ import annotations

import gzip
import json
import zipfile
from io import BytesIO
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
GT = json.loads((HERE.parent / "evaluation" / "scene_gt.json").read_text())
HEADER = "scene_id,im_id,obj_id,score,R,t,time"


def nearest_rotation(R):
    U, _, Vt = np.linalg.svd(np.reshape(R, (3, 3)))
    return (U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt).ravel().tolist()


def row(im, obj, score=0.9, time=0.25, R=None, t=None):
    g = next(g for g in GT[str(im)] if g["obj_id"] == obj)
    R = gt_R(im, obj) if R is None else R
    t = g["cam_t_m2c"] if t is None else t
    rs = R if isinstance(R, str) else " ".join(repr(float(x)) for x in R)
    ts = t if isinstance(t, str) else " ".join(repr(float(x)) for x in t)
    return f"2,{im},{obj},{score},{rs},{ts},{time}"


def base_rows():
    return [row(3, 1, 0.9), row(3, 11, 0.8), row(8, 1, 0.7), row(8, 11, 0.6)]


def text(rows, header=HEADER):
    return "\n".join(([header] if header is not None else []) + rows) + "\n"


def gt_R(im, obj, raw=False):
    R = next(g for g in GT[str(im)] if g["obj_id"] == obj)["cam_R_m2c"]
    return R if raw else nearest_rotation(R)


def gt_t(im, obj):
    return next(g for g in GT[str(im)] if g["obj_id"] == obj)["cam_t_m2c"]


CASES = []


def case(name, data, kind, line, message, *, severity="error", ok=None, bundle=False):
    if ok is None:
        ok = severity != "error"
    CASES.append(dict(file=name, data=data, kind=kind, line=line, message=message,
                      severity=severity, ok=ok, bundle=bundle))


def build():
    b = base_rows()
    case("missing_column.csv", text(b, "scene_id,im_id,obj_id,score,R,t"), "header", 1,
         "missing column 'time'")
    case("misspelled_column.csv", text(b, "scene_id,image_id,obj_id,score,R,t,time"),
         "header", 1, "misspelled column 'image_id': did you mean 'im_id'?")
    case("extra_column.csv", text([r + ",x" for r in b], HEADER + ",method"), "header", 1,
         "unexpected column 'method'")
    case("duplicate_column.csv", text(b, HEADER + ",score"), "header", 1,
         "column 'score' appears twice")
    r = b.copy()
    r[1] = r[1].rsplit(",", 1)[0]
    case("too_few_fields.csv", text(r), "field_count", 3,
         "expected 7 comma-separated fields, found 6")
    r = b.copy()
    r[2] = r[2].replace("2,8,1,", "2,,1,", 1)
    case("empty_field.csv", text(r), "empty_field", 4, "empty im_id field")
    r = b.copy()
    r[0] = r[0].replace(",0.9,", ",high,", 1)
    case("non_numeric_score.csv", text(r), "not_a_number", 2, "score is not a number")
    r = b.copy()
    r[3] = row(8, 11, "nan")
    case("nan_score.csv", text(r), "score", 5, "score is NaN or infinite")
    r = b.copy()
    r[1] = row(3, 11, t="inf 0 1000")
    case("inf_translation.csv", text(r), "not_finite", 3, "t contains NaN or inf")
    r = b.copy()
    R = list(gt_R(3, 1))
    R[4] = float("nan")
    r[0] = row(3, 1, R=R)
    case("nan_rotation.csv", text(r), "not_finite", 2, "R contains NaN or inf")
    r = b.copy()
    r[2] = row(8, 1, R=" ".join(repr(x) for x in gt_R(8, 1)[:8]))
    case("rotation_8_numbers.csv", text(r), "R_count", 4,
         "R must be 9 space-separated numbers")
    r = b.copy()
    r[2] = row(8, 1, R=[1.03 * x for x in gt_R(8, 1)])  # |R^T R - I| = 0.061 > 0.05
    case("not_a_rotation.csv", text(r), "not_rotation", 4, "R is not a rotation")
    r = b.copy()
    r[1] = row(3, 11, R=[1.004 * x for x in gt_R(3, 11)])  # 0.008: a rounded rotation
    case("rotation_off_8e-3.csv", text(r), "rotation_projected", 3,
         "R is off orthonormal by 0.008", severity="warning")
    r = [row(im, o, s, R=gt_R(im, o, raw=True))
         for im, o, s in ((3, 1, 0.9), (3, 11, 0.8), (8, 1, 0.7), (8, 11, 0.6))]
    case("lmo_gt_rotations.csv", text(r), "rotation_projected", 2,
         "R is off orthonormal by 0.00029", severity="warning")
    r = b.copy()
    r[0] = row(3, 1, R=[-x for x in gt_R(3, 1)])
    case("reflection.csv", text(r), "reflection", 2, "determinant -1")
    r = b.copy()
    r[3] = row(8, 11, t=" ".join(repr(x) for x in gt_t(8, 11)[:2]))
    case("translation_2_numbers.csv", text(r), "t_count", 5,
         "t must be 3 space-separated numbers")
    rows_m = [row(im, o, s, t=[x / 1000 for x in gt_t(im, o)])
              for im, o, s in ((3, 1, 0.9), (3, 11, 0.8), (8, 1, 0.7), (8, 11, 0.6))]
    case("translation_in_metres.csv", text(rows_m), "t_metres", 2, "t looks like metres")
    r = b.copy()
    r[1] = r[1].replace("2,3,11,", "5,3,11,", 1)
    case("unknown_scene.csv", text(r), "unknown_image", 3,
         "image scene_id=5 im_id=3 is not in split", bundle=True)
    r = b.copy()
    r[1] = r[1].replace("2,3,11,", "2,3,5,", 1)
    case("unknown_object.csv", text(r), "unknown_object", 3, "object 5 is not in split",
         bundle=True)
    r = b + [row(39, 11, 0.5), row(3, 1, 0.5).replace("2,3,1,", "2,39,1,", 1)]
    case("object_not_in_image.csv", text(r), "object_not_in_image", 7,
         "object 1 is not in image (scene 2, image 39)", severity="warning", bundle=True)
    r = b + [b[1]]
    case("duplicate_row.csv", text(r), "duplicate", 6, "same ids and pose as line 3")
    r = b.copy()
    r[1] = row(3, 11, time=0.5)
    case("time_differs.csv", text(r), "time_differs", 3, "time differs within one image")
    r = b.copy()
    r[2] = row(8, 1, time=-2)
    case("negative_time.csv", text(r), "time", 4, "time must be seconds >= 0, or -1")
    r = b.copy()
    r[2] = row(8, 1, -0.5)
    case("negative_score.csv", text(r), "score_negative", 4, "negative score",
         severity="warning")
    r = b.copy()
    r[3] = r[3].replace("2,8,11,", "2,8,11.5,", 1)
    case("non_integer_id.csv", text(r), "id", 5, "obj_id must be a non-negative integer")
    case("empty.csv", "", "empty_file", 1, "file is empty", severity="warning")
    case("header_only.csv", HEADER + "\n", "empty_file", 1, "header but no estimates",
         severity="warning")
    case("no_header.csv", text(b, None), "no_header", 1, "no header line",
         severity="warning")
    case("binary.csv", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)), "binary",
         3, "file is not text")
    case("latin1.csv", text(b).replace("2,8,1,0.7", "2,8,1,0.7\xe9").encode("latin-1"),
         "encoding", 4, "not UTF-8")
    case("utf16.csv", text(b).encode("utf-16"), "encoding", 1, "UTF-16")
    gz = gzip.compress(text(b * 50).encode(), mtime=0)
    case("truncated.csv.gz", gz[: len(gz) * 2 // 3], "gzip_truncated", None,
         "gzip file is truncated")
    zbuf = BytesIO()
    with zipfile.ZipFile(zbuf, "w") as zf:
        zf.writestr(zipfile.ZipInfo("results.csv", date_time=(1980, 1, 1, 0, 0, 0)), text(b))
    case("zipped.csv", zbuf.getvalue(), "archive", 1, "zip archive")
    windows = ("\ufeff" + text([x.replace(",", ", ") + "   " for x in b])).replace("\n", "\r\n")
    case("bom_crlf_spaces.csv", windows.encode("utf-8"), "", None, "", severity="", ok=True,
         bundle=True)
    case("valid.csv.gz", gzip.compress(text(b).encode(), mtime=0), "", None, "",
         severity="", ok=True, bundle=True)


def main():
    build()
    expected = []
    for c in CASES:
        data = c.pop("data")
        (HERE / c["file"]).write_bytes(data.encode() if isinstance(data, str) else data)
        expected.append(c)
    (HERE / "EXPECTED.json").write_text(json.dumps(expected, indent=1) + "\n")
    print(f"{len(expected)} files")


if __name__ == "__main__":
    main()
