"""A study's results: results.csv streamed one flushed row at a time, and summary.md.

:class:`ResultsFile` appends each finished run (a torn last line of an interrupted study is
dropped, ``--resume`` keeps the rest) and sorts the file by run id at the end;
:func:`write_summary` writes the tables per controller and per factor.
"""

import csv
import io
import math
import os

import numpy as np

from .spec import StudyError

LABELS = {"cl": "CL-HBVS", "ad": "Ad-HBVS", "2.5d": "2.5-D VS", "ibvs": "IBVS"}


def read_complete_lines(path):
    """Return the bytes of ``path`` up to its last newline, cutting a torn last line off."""
    with open(path, "rb") as f:
        raw = f.read()
    if raw and not raw.endswith(b"\n"):        # killed mid-line: keep the complete lines
        raw = raw[:raw.rfind(b"\n") + 1]
        with open(path, "wb") as f:
            f.write(raw)
    return raw


class ResultsFile:
    """results.csv, appended one flushed row at a time; a torn last line is dropped."""

    def __init__(self, path, columns, resume):
        self.path, self.columns = path, list(columns)
        self.done = {}
        if os.path.exists(path):
            if not resume:
                raise StudyError(f"--out: {path} exists (pass --resume to continue that "
                                 f"study, or choose another --out)")
            self._load()
        self.f = open(path, "a", encoding="utf-8", newline="")
        self.w = csv.DictWriter(self.f, self.columns, extrasaction="raise")
        if not self.done and self.f.tell() == 0:
            self.w.writeheader()
            self.f.flush()

    def _load(self):
        raw = read_complete_lines(self.path)
        if not raw:
            return
        reader = csv.DictReader(io.StringIO(raw.decode("utf-8")))
        if reader.fieldnames != self.columns:
            raise StudyError(f"--resume: {self.path} has columns {reader.fieldnames}, this "
                             f"study writes {self.columns}")
        for row in reader:
            self.done[row["run_id"]] = row

    def write(self, row):
        """Append one row and flush it."""
        self.w.writerow({k: _cell(row.get(k)) for k in self.columns})
        self.f.flush()
        self.done[row["run_id"]] = row

    def close(self):
        """Close the file (the rows are already flushed)."""
        self.f.close()

    def finalize(self, order):
        """Rewrite the file sorted by run id (atomic rename)."""
        with open(self.path, encoding="utf-8", newline="") as f:
            rows = list(csv.DictReader(f))
        rank = {rid: i for i, rid in enumerate(order)}
        rows.sort(key=lambda r: (rank.get(r["run_id"], len(rank)), r["run_id"]))
        tmp = self.path + ".tmp"
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            w.writeheader()
            w.writerows(rows)
        os.replace(tmp, self.path)
        return rows


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return v


def cell_float(row, key):
    """Return the number in ``row[key]`` (a results.csv cell); nan when empty or not one."""
    v = row.get(key, "")
    try:
        return float(v) if v not in ("", None) else math.nan
    except ValueError:
        return math.nan


def _pct(vals, q):
    vals = [v for v in vals if math.isfinite(v)]
    return float(np.percentile(vals, q)) if vals else math.nan


def format_value(v, digits=2):
    """Format ``v`` with ``digits`` decimals; "-" for None or a non-finite number."""
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) \
        else f"{v:.{digits}f}"


def _group_table(rows, key_fn, key_names):
    groups = {}
    for r in rows:
        groups.setdefault(key_fn(r), []).append(r)
    head = key_names + ["runs", "errors", "converged", "t 1 px p50 [s]", "t 1 cm p50 [s]",
                        "t 1 cm p90 [s]", "depth err p50 / p90 / p99 [mm]",
                        "final px err p90", "tag in view"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(groups, key=lambda k: [str(x) for x in k]):
        g = groups[key]
        ok = [r for r in g if r["status"] == "ok"]
        conv = [r for r in ok if r["converged"] == "true"]
        t1 = [cell_float(r, "t_1px_s") for r in conv]
        tc = [cell_float(r, "t_1cm_s") for r in conv]
        de = [cell_float(r, "final_depth_err_mm") for r in ok]
        depth = "n/a (no estimate)" if not any(math.isfinite(v) for v in de) else \
            " / ".join(f"{_pct(de, q):.3g}" for q in (50, 90, 99))
        view = sum(r["tag_in_view"] == "true" for r in ok)
        lines.append("| " + " | ".join(
            [str(k) for k in key] +
            [str(len(g)), str(len(g) - len(ok)), f"{100.0 * len(conv) / len(g):.1f} %",
             format_value(_pct(t1, 50)), format_value(_pct(tc, 50)),
             format_value(_pct(tc, 90)), depth,
             format_value(_pct([cell_float(r, "final_pixel_err_px") for r in ok], 90)),
             f"{100.0 * view / len(g):.1f} %"]) + " |")
    return lines


def _bins(rows, key, n=3):
    vals = sorted(cell_float(r, key) for r in rows)
    if not vals:
        return lambda r: "-"
    edges = [vals[min(len(vals) - 1, int(len(vals) * i / n))] for i in range(1, n)]

    def label(r):
        v = cell_float(r, key)
        lo = vals[0]
        for e in edges:
            if v < e:
                return f"[{lo:.3g}, {e:.3g})"
            lo = e
        return f"[{lo:.3g}, {vals[-1]:.3g}]"
    return label


def label_of(controller):
    """Human name of a controller id (CL-HBVS, Ad-HBVS, 2.5-D VS, IBVS)."""
    return LABELS.get(controller, controller)


def write_summary(study, rows, out_dir, wall_s, workers, command):
    """Write OUT/summary.md (tables per factor) and return its text."""
    n = len(rows)
    errors = [r for r in rows if r["status"] != "ok"]
    ctl = lambda r: label_of(r["controller"])  # noqa: E731
    lines = [f"# Study {study.name}", "",
             f"`{command}`", "",
             f"{n} runs ({study.samples} samples x {len(study.combos)} grid points), "
             f"{study.duration:g} s of simulated time each, seed {study.seed}; "
             f"{len(errors)} failed; wall time of this invocation {wall_s:.1f} s on {workers} "
             f"worker(s).", "",
             "Converged: image error < 1 px (|u~|, |v~| < 1 px, |ln alpha| < 0.01, "
             "||e_omega|| < 0.01 rad) and camera within 1 cm of the reference pose, both "
             "holding until the end of the first segment. Times are those of converged runs; "
             "depth error = |z_hat - z| at the end (CL/Ad only). In the plots, values "
             "<= 1e-6 are drawn at 1e-6.", "",
             "## Per controller", ""]
    lines += _group_table(rows, lambda r: (ctl(r),), ["controller"])
    for key in study.factor_columns[1:]:
        if len(study.grid[key]) > 1:
            lines += ["", f"## Per {key}", ""]
            lines += _group_table(rows, lambda r, k=key: (ctl(r), r[k]), ["controller", key])
    if any(w > 0 for w in study.joint_half_width):
        lines += ["", "## Per initial camera offset (tertiles of the drawn starts)", ""]
        b = _bins(rows, "init_pos_offset_cm")
        lines += _group_table(rows, lambda r: (ctl(r), b(r)), ["controller", "offset [cm]"])
    if study.x_hat0_box is not None:
        lines += ["", "## Per initial estimate error ||x_hat0 - x|| (tertiles)", ""]
        b = _bins(rows, "x_hat0_err_m")
        lines += _group_table(rows, lambda r: (ctl(r), b(r)), ["controller", "error [m]"])
    if errors:
        lines += ["", "## Failed runs", ""]
        for r in errors[:20]:
            lines.append(f"- {r['run_id']} ({r['controller']}): {r['error']}")
        if len(errors) > 20:
            lines.append(f"- ... and {len(errors) - 20} more (results.csv)")
    lines += ["", "Plots: convergence_map.png, errors.png."]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out_dir, "summary.md"), "w", encoding="utf-8") as f:
        f.write(text)
    return text
