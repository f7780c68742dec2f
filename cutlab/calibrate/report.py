"""The calibration report: ratio tables, gains, spread, transfer (markdown) and overlays (PNG)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cutlab.atomic import write_text_atomic
from cutlab.calibrate.document import CalibrationDoc, RunRatios
from cutlab.calibrate.rig_replay import METRICS, RealRun, replay, replayed_part
from cutlab.rig.config import RigConfig
from cutlab.rig.objects import ObjectClass

# Pipes escaped: these are Markdown table headers (an unescaped | splits the cell).
_LABELS = {"descent_rate": "descent rate", "peak_fz": "peak \\|F_z\\|", "peak_fy": "peak \\|F_y\\|",
           "y_amplitude": "Y amplitude"}


def replay_overlay(path: Path, run: RealRun, sims: dict[str, tuple[ObjectClass, RigConfig]],
                   seed: int) -> None:
    """``run``'s F_z, F_y and Z against its replay under each of ``sims`` (label -> class, rig), PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    axes[0].plot(run.tf, run.fz, color="black", lw=1, label="real")
    axes[1].plot(run.tf, run.fy, color="black", lw=1, label="real")
    axes[2].plot(run.t, 1e3 * (run.z - run.z[0]), color="black", lw=1.2, label="real")
    for (label, (cls, config)), color in zip(sims.items(), ("tab:blue", "tab:orange"), strict=False):
        t, fk, force, _ = replayed_part(run, replay(run, cls, seed, config))
        axes[0].plot(t, force[:, 2], color=color, lw=1, label=label)
        axes[1].plot(t, force[:, 1], color=color, lw=1, label=label)
        axes[2].plot(t, 1e3 * (fk[:, 2] - fk[0, 2]), color=color, lw=1.2, label=label)
    axes[0].set_ylabel("F_z (N)")
    axes[1].set_ylabel("F_y (N)")
    axes[2].set_ylabel("Z from start (mm)")
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(f"run {run.run}: sim vs real")
    axes[0].legend(loc="upper left", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _table(rows: list[RunRatios]) -> list[str]:
    head = ("| run | split | " + " | ".join(_LABELS[k] for k in METRICS)
            + " | RMS F_z (N) | RMS F_y (N) | F_y asymmetry real / sim |")
    out = [head, "|" + "---|" * (len(METRICS) + 5)]
    for r in rows:
        out.append(f"| {r.run} | {r.split} | "
                   + " | ".join(f"{getattr(r, f'{k}_ratio'):.2f}" for k in METRICS)
                   + f" | {r.rms_fz_n:.2f} | {r.rms_fy_n:.2f} | {r.real_fy_asymmetry:.2f} / "
                   f"{r.sim_fy_asymmetry:.2f} |")
    return out


def _at_bound(factor: float, bound: float | None) -> str:
    """' (at its bound)' where a factor lies within 2 % of its bound's log: the fit wanted more."""
    if not bound or factor <= 0:
        return ""
    near = abs(abs(math.log(factor)) - math.log(bound)) < 0.02 * math.log(bound)
    return " (**at its bound**)" if near else ""


def _nanmedian(values: list[float]) -> float:
    finite = [v for v in values if np.isfinite(v)]
    return float(np.median(finite)) if finite else float("nan")


def _medians_row(label: str, med: dict[str, float] | None) -> list[str]:
    return [] if med is None else [f"| {label} | " + " | ".join(f"{med[k]:.2f}" for k in METRICS) + " |"]


def write_report(folder: Path, doc: CalibrationDoc, fitted: dict[str, ObjectClass],
                 priors: dict[str, ObjectClass], runs: dict[str, dict[str, RealRun]],
                 fitted_config: RigConfig, prior_config: RigConfig, n_overlays: int = 2) -> Path:
    """Write ``report.md`` and ``figures/*.png`` into ``folder``; returns the markdown path."""
    figures = folder / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for stale in figures.glob("overlay-*.png"):  # from an earlier calibration into this folder
        stale.unlink()
    lines = [f"# Calibration of {', '.join(f'`{c}`' for c in doc.classes)} against `{doc.dataset}`", "",
             f"Mode: {doc.mode}; seed {doc.seed}; gains {doc.gain}; cutlab {doc.cutlab_version}.", ""]
    if doc.mode == "fit":
        lines += [f"Loss {doc.loss:.4f} (literature prior {doc.prior_loss:.4f}) after {doc.evaluations} "
                  "rig evaluations (CMA-ES).", ""]
    if doc.rig_factors:
        bounds = f"; bounds ×{1 / doc.rig_bound:.3g}–×{doc.rig_bound:.3g}" if doc.rig_bound else ""
        lines += [f"Rig-wide factors (multipliers of the current RigConfig values{bounds}): "
                  + ", ".join(f"{k} ×{v:.3f} → {doc.rig_values[k]:.4g}{_at_bound(v, doc.rig_bound)}"
                              for k, v in doc.rig_factors.items())
                  + ".", ""]
    conflicts = doc.conflicts
    lines += ["## Gains", "", f"{len(doc.gains)} runs; replayed with the {doc.gain} K_a. "
              + (f"**{len(conflicts)} descriptions contradict their logs:** "
                 + "; ".join(g.conflict or "" for g in conflicts) if conflicts else
                 "Every description agrees with its logs (within a factor 2)."), "",
              "| run | K_a described | K_a identified | R² | realised / commanded velocity |",
              "|---|---|---|---|---|"]
    for g in doc.gains:
        lines.append(f"| {g.run} | {'-' if g.k_a_described is None else f'{g.k_a_described:g}'} | "
                     f"{'-' if g.k_a_identified is None else f'{g.k_a_identified:.5f}'} | {g.r2:.5f} | "
                     f"{'-' if g.tracking is None else f'{g.tracking:.2f}'} |")
    lines.append("")
    for name, res in doc.classes.items():
        rows = [r for r in doc.runs if r.object == name]
        lines += [f"## {name}", ""]
        if res.multipliers:
            lines += ["Multipliers of the literature values: "
                      + ", ".join(f"{k} ×{v:.3f}" for k, v in res.multipliers.items()) + ".", ""]
        lines += ["| | " + " | ".join(_LABELS[k] for k in METRICS) + " |", "|---|" + "---|" * len(METRICS),
                  *_medians_row("held-out runs", res.median_ratio),
                  *_medians_row("fit runs", res.median_ratio_fit),
                  *_medians_row("held-out, literature prior", res.median_ratio_prior), ""]
        asym_real, asym_sim = (_nanmedian([getattr(r, k) for r in rows])
                               for k in ("real_fy_asymmetry", "sim_fy_asymmetry"))
        lines += [f"Lateral force by stroke direction (mean |F_y| on +Y strokes over -Y strokes, median): "
                  f"real {asym_real:.2f}, sim {asym_sim:.2f}.", "",
                  "Per run (sim/real):", "", *_table(rows), ""]
        if res.skipped:
            lines += ["Skipped: " + "; ".join(res.skipped), ""]
        check = [r.run for r in rows if r.split == "check"]
        chosen = (check + [r for r in sorted(runs[name]) if r not in check])[:n_overlays]
        sims = {"sim (calibrated)": (fitted[name], fitted_config)}
        if doc.mode == "fit":
            sims["sim (literature prior)"] = (priors[name], prior_config)
        for run_id in chosen:
            png = f"overlay-{run_id.replace('/', '_')}.png"
            replay_overlay(figures / png, runs[name][run_id], sims, doc.seed)
            lines.append(f"![{run_id}](figures/{png})")
        lines.append("")
    if doc.spread:
        lines += ["## Spread (bootstrap over runs, 5th-95th percentile of each multiplier)", "",
                  "| parameter | best | 5 % | median | 95 % |", "|---|---|---|---|---|"]
        lines += [f"| {k} | {s.best:.3f} | {s.p05:.3f} | {s.p50:.3f} | {s.p95:.3f} |"
                  for k, s in doc.spread.items()]
        lines.append("")
    if doc.transfer:
        lines += ["## Transfer (leave one class out)", "",
                  "Rig-wide factors fitted on one class alone, applied to another class's literature "
                  "prior, checked on its held-out runs.", "",
                  "| fitted on | checked on | rig factors | "
                  + " | ".join(_LABELS[k] for k in METRICS) + " |",
                  "|---|---|---|" + "---|" * len(METRICS)]
        for t in doc.transfer:
            factors = ", ".join(f"{k.removesuffix('_scale')} ×{v:.2f}" for k, v in t.rig_factors.items())
            lines.append(f"| {t.fitted_on} | {t.checked} | {factors} | "
                         + " | ".join(f"{t.median_ratio[k]:.2f}" for k in METRICS) + " |")
        lines.append("")
    path = folder / "report.md"
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path
