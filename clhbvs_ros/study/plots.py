"""A study's plots (matplotlib, Agg): convergence_map.png, errors.png, sensitivity.png."""

import math
import os

import numpy as np

from .results import cell_float, label_of
from .spec import CALIBRATION_KINDS, parse_calibration_error


def write_plots(study, rows, out_dir):
    """convergence_map.png (initial offset vs outcome) and errors.png (distributions)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(1, len(ctls), figsize=(4.2 * len(ctls), 3.8), squeeze=False,
                             sharex=True, sharey=True)
    for ax, c in zip(axes[0], ctls):
        g = [r for r in rows if r["controller"] == c]
        for kind, color, marker in (("converged", "tab:green", "o"),
                                    ("not converged", "tab:red", "x"),
                                    ("error", "black", "s")):
            sel = [r for r in g if (r["status"] != "ok") == (kind == "error") and
                   (kind == "error" or (r["converged"] == "true") == (kind == "converged"))]
            ax.scatter([cell_float(r, "init_pos_offset_cm") for r in sel],
                       [cell_float(r, "init_rot_offset_deg") for r in sel], s=14, c=color,
                       marker=marker, label=f"{kind} ({len(sel)})")
        ax.set_title(label_of(c))
        ax.set_xlabel("initial camera offset [cm]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("initial camera rotation [deg]")
    fig.suptitle(f"{study.name}: convergence over the initial perturbation")
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "convergence_map.png"), dpi=90)
    plt.close(fig)

    panels = (("final_pixel_err_px", "final pixel error [px]"),
              ("final_pos_err_cm", "final camera position error [cm]"),
              ("t_1px_s", "time to 1 px [s] (converged runs)"),
              ("final_depth_err_mm", "final depth error |z_hat - z| [mm]"))
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    for ax, (key, title) in zip(axes, panels):
        span = []
        for c in ctls:
            v = np.sort([cell_float(r, key) for r in rows if r["controller"] == c
                         and r["status"] == "ok"])
            v = np.maximum(v[np.isfinite(v)], 1e-6)
            if v.size:
                ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", label=label_of(c))
                span += [v[0], v[-1]]
        ax.set_xscale("log")
        if span:             # at least two decades (a one-value axis makes the locator crawl)
            lo, hi = min(span), max(span)
            mid = math.sqrt(lo * hi)
            ax.set_xlim(min(lo, mid / 10.0) / 1.5, max(hi, mid * 10.0) * 1.5)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("fraction of runs")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(f"{study.name}: error distributions (empirical CDFs)")
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "errors.png"), dpi=90)
    plt.close(fig)
    if len(study.grid.get("calibration_error", ())) > 1:
        write_sensitivity_plot(study, rows, out_dir)


def write_sensitivity_plot(study, rows, out_dir):
    """sensitivity.png: median final |z_hat - z| and pose error per calibration error."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ctls = list(dict.fromkeys(r["controller"] for r in rows))
    kinds = [k for k in CALIBRATION_KINDS
             if any(k in parse_calibration_error(v) for v in study.grid["calibration_error"])]
    units = {"rotation_deg": "hand-eye rotation error [deg]",
             "translation_mm": "hand-eye translation error [mm]",
             "K_pct": "focal length error [%]"}
    metrics = (("final_depth_err_mm", "final |z_hat - z| [mm]"),
               ("final_pos_err_cm", "final camera position error [cm]"))
    fig, axes = plt.subplots(len(metrics), len(kinds), figsize=(4.2 * len(kinds), 6.4),
                             squeeze=False)
    for j, kind in enumerate(kinds):
        for i, (key, title) in enumerate(metrics):
            ax = axes[i][j]
            for c in ctls:
                pts = []
                for r in rows:
                    err = parse_calibration_error(r["calibration_error"])
                    if r["controller"] != c or r["status"] != "ok" or set(err) - {kind}:
                        continue
                    pts.append((err.get(kind, 0.0), cell_float(r, key)))
                xs = sorted({x for x, _ in pts})
                ys = [np.nanmedian([y for x2, y in pts if x2 == x]) for x in xs]
                if xs and np.any(np.isfinite(ys)):
                    ax.plot(xs, np.maximum(ys, 1e-4), "o-", label=label_of(c))
            ax.set_yscale("log")
            ax.set_xlabel(units[kind])
            ax.set_ylabel(title)
            ax.grid(True, alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
    fig.suptitle(f"{study.name}: what calibration errors cost (median over samples; "
                 f"values <= 1e-4 drawn at 1e-4)", fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "sensitivity.png"), dpi=80)
    plt.close(fig)
