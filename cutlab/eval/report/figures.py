"""The report's matplotlib figures, rendered to PNG bytes without pyplot."""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np
import pandas as pd

from cutlab.eval.report.document import num
from cutlab.eval.report.trials import Trial

_DPI = 110


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, metadata={"Software": None})
    return buf.getvalue()


def _new_figure(width: float, height: float) -> Any:
    # A bare Figure renders with Agg and touches no pyplot state (safe in worker threads).
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def rate_chart(summary: pd.DataFrame, objects: list[str], controllers: list[str], colors: dict[str, str],
                results: pd.DataFrame, unseen: set[str]) -> bytes:
    """Grouped bars: classes on x, one bar per controller (mean ± std), trials as dots, k/n above;
    hatched bars have incomplete trials."""
    fig = _new_figure(max(6.0, 1.1 * len(objects) * max(1, len(controllers)) / 2 + 2.5), 4.2)
    ax = fig.add_subplot()
    width = 0.8 / max(1, len(controllers))
    x = np.arange(len(objects), dtype=np.float64)
    by_key = {(r.object, r.controller): r for r in summary.itertuples()}
    top = 0.0
    labelled: set[str] = set()
    for j, ctrl in enumerate(controllers):
        xs = x + (j - (len(controllers) - 1) / 2) * width
        for i, obj in enumerate(objects):
            row = by_key.get((obj, ctrl))
            if row is None:
                continue
            mean = float(row.rate_mean_mm_s) if math.isfinite(row.rate_mean_mm_s) else 0.0
            std = float(row.rate_std_mm_s) if math.isfinite(row.rate_std_mm_s) else 0.0
            incomplete = row.completions < row.trials
            ax.bar(xs[i], mean, width * 0.92, yerr=std, capsize=3, color=colors[ctrl],
                   edgecolor="black", linewidth=0.6, hatch="//" if incomplete else None,
                   label=None if ctrl in labelled else ctrl)
            labelled.add(ctrl)
            pts = results[(results["object"] == obj) & (results["controller"] == ctrl)]["cutting_rate_mm_s"]
            pts = pts.to_numpy(dtype=np.float64)
            ax.plot(np.full(pts.shape, xs[i]), pts, "o", ms=2.5, color="black", alpha=0.6, zorder=3)
            finite = pts[np.isfinite(pts)]
            peak = max(mean + std, float(finite.max()) if finite.size else 0.0)
            top = max(top, peak)
            ax.annotate(f"{row.completions}/{row.trials}", (xs[i], peak), xytext=(0, 3),
                        textcoords="offset points", ha="center", fontsize=7)
    from matplotlib.patches import Patch

    ax.set_xticks(x, [f"{o}*" if o in unseen else o for o in objects])
    ax.set_ylim(0.0, max(1.0, top * 1.2))
    ax.set_ylabel("cutting rate (mm/s)")
    ax.set_title("Cutting rate per class: mean ± std over trials, k/n completed"
                 + (" (* unseen class)" if unseen else ""), fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    if any(r.completions < r.trials for r in summary.itertuples()):
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="//", label="incomplete trials"))
    ax.legend(handles=handles, fontsize=8, loc="upper right")
    return _png(fig)


def _mark(ax: Any, trial: Trial) -> None:
    """Shade force-critical samples; lines at the protective stop and the stall onset."""
    assert trial.t is not None and trial.critical is not None
    if trial.critical.any():
        ax.fill_between(trial.t, 0, 1, where=trial.critical, step="mid", color="tab:red", alpha=0.15,
                        linewidth=0, transform=ax.get_xaxis_transform())
    if trial.stop_s is not None:
        ax.axvline(trial.stop_s, color="tab:red", lw=1.2)
    if trial.stall_s is not None:
        ax.axvline(trial.stall_s, color="tab:orange", lw=1.2, ls="--")


def critical_figure(obj: str, seed: Any, trials: list[Trial], critical_force: float,
                     table_height: float, control_rate: float) -> bytes:
    """Columns: controllers of one seed; rows: F_r, position, F_s (Y and Z; |F_s| too)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    fig = _new_figure(4.6 * len(trials) + 0.6, 7.6)
    axes = fig.subplots(3, len(trials), sharex="col", squeeze=False)
    for col, trial in enumerate(trials):
        top = axes[0, col]
        top.set_title(f"{trial.controller} (seed {seed}): {trial.row.get('outcome', '?')}", fontsize=9)
        if trial.record is None:
            for ax in axes[:, col]:
                ax.text(0.5, 0.5, trial.note or "no trial log", ha="center", va="center",
                        transform=ax.transAxes, fontsize=8, wrap=True)
                ax.set_xticks([])
                ax.set_yticks([])
            continue
        rec, t = trial.record, trial.t
        assert t is not None
        if rec.reference_force is not None:
            top.plot(t, rec.reference_force[:, 1], lw=0.9, label="F_r Y")
            top.plot(t, rec.reference_force[:, 2], lw=0.9, label="F_r Z")
        else:
            top.text(0.5, 0.5, "no F_r logged", ha="center", va="center", transform=top.transAxes)
        mid = axes[1, col]
        mid.plot(t, 1e3 * rec.position[:, 1], lw=0.9, label="Y")
        mid.plot(t, 1e3 * (rec.position[:, 2] - table_height), lw=0.9, label="Z above table")
        if trial.sidecar is not None:
            _overlay_prediction(mid, trial, table_height, control_rate)
        bot = axes[2, col]
        bot.plot(t, rec.force[:, 1], lw=0.8, label="F_s Y")
        bot.plot(t, rec.force[:, 2], lw=0.8, label="F_s Z")
        bot.plot(t, np.linalg.norm(rec.force, axis=1), lw=0.8, color="black", label="|F_s|")
        bot.axhline(critical_force, color="tab:red", lw=0.7, ls=":")
        bot.set_xlabel("time (s)")
        for ax in axes[:, col]:
            _mark(ax, trial)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
    axes[0, 0].set_ylabel("F_r (N)")
    axes[1, 0].set_ylabel("position (mm)")
    axes[2, 0].set_ylabel("F_s (N)")
    handles = [Patch(color="tab:red", alpha=0.15, label=f"|F_s| > {critical_force:g} N"),
               Line2D([], [], color="tab:red", lw=1.2, label="protective stop"),
               Line2D([], [], color="tab:orange", lw=1.2, ls="--", label="stall onset")]
    if any(t.sidecar is not None for t in trials):
        handles.append(Line2D([], [], color="tab:purple", lw=1.0, ls="--", label="MPC predicted Z"))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8)
    fig.suptitle(f"Force-critical points: {obj}", fontsize=11)
    return _png(fig)


def _overlay_prediction(ax: Any, trial: Trial, table_height: float, control_rate: float) -> None:
    """The MPC's predicted Z at the critical instants (first critical sample, stop, stall onset)."""
    assert trial.sidecar is not None and trial.t is not None and trial.record is not None
    t0 = int(trial.record.t_ns[0])
    steps = (np.asarray(trial.sidecar["t_ns"], dtype=np.int64) - t0) * 1e-9
    predicted = trial.sidecar["predicted"]
    rig = trial.record.info.rig
    if isinstance(rig.get("control_rate"), int | float) and rig["control_rate"] > 0:
        control_rate = float(rig["control_rate"])  # the trial's own rate, where it logged one
    instants = []
    if trial.critical is not None and trial.critical.any():
        instants.append(float(trial.t[np.argmax(trial.critical)]))
    instants += [s for s in (trial.stop_s, trial.stall_s) if s is not None]
    for instant in instants:
        s = int(np.searchsorted(steps, instant, side="right")) - 1
        if s < 0:
            continue
        tp = steps[s] + np.arange(1, predicted.shape[1] + 1) / control_rate
        ax.plot(tp, 1e3 * (predicted[s, :, 2] - table_height), color="tab:purple", lw=1.0, ls="--")


def potato_figure(seed: Any, trials: list[Trial], table_height: float) -> bytes:
    """Two stacked panels (primary, baseline): knife Y and Z (mm) over time, same axes."""
    fig = _new_figure(8.0, 6.0)
    axes = fig.subplots(len(trials), 1, sharex=True, sharey=True, squeeze=False)[:, 0]
    for ax, trial in zip(axes, trials, strict=True):
        rate = num(trial.row.get("cutting_rate_mm_s"))
        ax.set_title(f"{trial.controller} (seed {seed}): {trial.row.get('outcome', '?')}, "
                     f"{rate} mm/s", fontsize=9)
        if trial.record is None:
            ax.text(0.5, 0.5, trial.note or "no trial log", ha="center", va="center", transform=ax.transAxes)
            continue
        assert trial.t is not None
        ax.plot(trial.t, 1e3 * trial.record.position[:, 1], lw=0.9, label="Y")
        ax.plot(trial.t, 1e3 * (trial.record.position[:, 2] - table_height), lw=0.9, label="Z above table")
        ax.set_ylabel("position (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Potato: knife position per controller, same seed", fontsize=11)
    return _png(fig)
