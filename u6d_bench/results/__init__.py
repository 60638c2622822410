"""The result CSV (BOP19 format): read, validate with line-numbered problems, write.

``scene_id,im_id,obj_id,score,R,t,time``: R 9 numbers row-major, t 3 numbers in
millimetres, time in seconds (the same on every row of an image, -1 if unknown).
Inside the library everything is metres (:class:`~u6d_bench.records.ResultTable`).
"""

from u6d_bench.results.parse import COLUMNS, HEADER
from u6d_bench.results.problems import Problem, ValidationReport
from u6d_bench.results.read import InvalidResultFile, checked_table, read_results
from u6d_bench.results.validate import validate_file
from u6d_bench.results.write import ResultWriter, format_rows, write_results

__all__ = [
    "COLUMNS",
    "HEADER",
    "InvalidResultFile",
    "Problem",
    "ResultWriter",
    "ValidationReport",
    "checked_table",
    "format_rows",
    "read_results",
    "validate_file",
    "write_results",
]
