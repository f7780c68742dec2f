"""The campaign report: cutting rates, paired comparisons, seen/unseen classes, force-critical points.

:func:`write_report` writes ``report.md``, a self-contained ``report.html`` (figures inlined as
base64 PNG) and ``figures/*.png`` into a campaign folder. Both documents are rendered from one list
of blocks, so they always say the same thing. Trial logs that are missing or unreadable are named
in the report instead of failing it: a campaign whose MCAPs were pruned still gets its tables.
"""

from __future__ import annotations

import base64
import html
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from cutlab.atomic import write_bytes_atomic, write_text_atomic
from cutlab.errors import InputError
from cutlab.eval.stats import PairedComparison, paired_difference, summarise
from cutlab.trial import TrialRecord

#: Defaults of the thresholds when ``campaign["rig"]`` does not give them (``RigConfig``'s).
CRITICAL_FORCE_N = 10.0
STOP_FORCE_N = 15.0
#: Stall: a window of at least this long (s) in which the cut depth advanced less than this (m).
STALL_WINDOW_S = 5.0
STALL_ADVANCE_M = 0.5e-3
#: Classes that always get a figure when present: the paper's force-critical and unseen cases.
FORCE_CRITICAL_CLASS = "carrot"
POTATO_CLASS = "potato"

_COLUMNS = ("object", "controller", "seed", "completed", "cutting_rate_mm_s")
_PALETTE = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink")
_OWN_FIGURES = ("cutting-rate.png", "force-critical-*.png", "potato-positions.png")
_DPI = 110


# ------------------------------------------------------------------------------- documents


@dataclass(frozen=True)
class _Figure:
    """A figure of the report: its PNG bytes and where it lives relative to the campaign."""

    rel: str
    png: bytes
    caption: str


# A block is ("h2"|"h3", text), ("p", text), ("ul", [items]), ("table", header, rows), ("fig", _Figure)
# or ("code", text). Text may hold `code` and **bold** spans, nothing else.
Block = tuple[Any, ...]

_CSS = """
body{font:15px/1.5 system-ui,-apple-system,"Segoe UI",sans-serif;color:#222;margin:0;background:#fafafa}
main{max-width:1100px;margin:0 auto;padding:1.5em 2em;background:#fff}
h1{font-size:1.6em;border-bottom:2px solid #ddd;padding-bottom:.2em}
h2{font-size:1.3em;margin-top:1.8em;border-bottom:1px solid #eee}
h3{font-size:1.1em;margin-top:1.4em}
table{border-collapse:collapse;margin:.8em 0;font-size:.92em}
th,td{border:1px solid #ddd;padding:.3em .6em;text-align:left}
th{background:#f3f3f3}
tr:nth-child(even) td{background:#fcfcfc}
code{background:#f3f3f3;padding:0 .25em;border-radius:3px;font-size:.92em}
pre{background:#f3f3f3;padding:.6em;overflow-x:auto}
figure{margin:1em 0}
figure img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.9em;color:#555}
"""


def _inline_html(text: str) -> str:
    """Escape, then turn the two span kinds that blocks may use into tags."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


def _cell(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _markdown(title: str, blocks: list[Block]) -> str:
    lines = [f"# {title}", ""]
    for block in blocks:
        kind = block[0]
        if kind in ("h2", "h3"):
            lines += ["#" * int(kind[1]) + " " + block[1], ""]
        elif kind == "p":
            lines += [block[1], ""]
        elif kind == "ul":
            lines += [f"- {item}" for item in block[1]] + [""]
        elif kind == "table":
            header, rows = block[1], block[2]
            lines.append("| " + " | ".join(_cell(h) for h in header) + " |")
            lines.append("|" + "---|" * len(header))
            lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
            lines.append("")
        elif kind == "fig":
            fig: _Figure = block[1]
            lines += [f"![{fig.caption}]({fig.rel})", "", f"*{fig.caption}*", ""]
        elif kind == "code":
            lines += ["```", block[1], "```", ""]
    return "\n".join(lines).rstrip() + "\n"


def _html(title: str, blocks: list[Block]) -> str:
    parts = [f"<h1>{_inline_html(title)}</h1>"]
    for block in blocks:
        kind = block[0]
        if kind in ("h2", "h3"):
            parts.append(f"<{kind}>{_inline_html(block[1])}</{kind}>")
        elif kind == "p":
            parts.append(f"<p>{_inline_html(block[1])}</p>")
        elif kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{_inline_html(i)}</li>" for i in block[1]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_html(str(h))}</th>" for h in block[1])
            body = "".join("<tr>" + "".join(f"<td>{_inline_html(str(c))}</td>" for c in row) + "</tr>"
                           for row in block[2])
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif kind == "fig":
            fig: _Figure = block[1]
            data = base64.b64encode(fig.png).decode("ascii")
            alt = html.escape(fig.caption.replace("`", ""))
            parts.append(f'<figure><img src="data:image/png;base64,{data}" alt="{alt}">'
                         f"<figcaption>{_inline_html(fig.caption)}</figcaption></figure>")
        elif kind == "code":
            parts.append(f"<pre><code>{html.escape(block[1], quote=False)}</code></pre>")
    plain = html.escape(title.replace("`", ""))
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{plain}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n<main>\n"
            + "\n".join(parts) + "\n</main>\n</body>\n</html>\n")


# ------------------------------------------------------------------------------- formatting


def _num(x: Any, spec: str = ".2f") -> str:
    """A number, or an en dash for NaN/None."""
    if x is None:
        return "–"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return "–" if not math.isfinite(v) else format(v, spec)


def _p(p: float) -> str:
    return "–" if not math.isfinite(p) else (f"{p:.4f}" if p >= 1e-4 else f"{p:.1e}")


def _compact(value: Any, depth: int = 0) -> str:
    """JSON-like text of ``value``, floats to 4 significant digits; top-level dicts without braces."""
    if isinstance(value, bool) or value is None:
        return str(value).lower() if value is not None else "null"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        inner = ", ".join(f"{k}: {_compact(v, depth + 1)}" for k, v in value.items())
        return inner if depth == 0 else "{" + inner + "}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_compact(v, depth + 1) for v in value) + "]"
    return str(value)


def _short(text: str, limit: int = 400) -> str:
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _names(value: Any) -> list[str]:
    """Names from a campaign list whose items are str or dicts with a ``name``."""
    if not isinstance(value, list | tuple):
        return []
    out = []
    for item in value:
        name = item.get("name") if isinstance(item, dict) else item
        if isinstance(name, str | int) and str(name) not in out:
            out.append(str(name))
    return out


def _ordered(preferred: list[str], present: Sequence[str]) -> list[str]:
    """``present`` in the campaign's order, then the rest in order of appearance."""
    seen = list(dict.fromkeys(present))
    return [p for p in preferred if p in seen] + [p for p in seen if p not in preferred]


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "_", name) or "_"


# ------------------------------------------------------------------------------- signals


def stall_onset(t_s: np.ndarray, depth_m: np.ndarray, window_s: float = STALL_WINDOW_S,
                advance_m: float = STALL_ADVANCE_M) -> float | None:
    """Start (s) of the last window of at least ``window_s`` in which the cut depth advanced by
    less than ``advance_m``; None when the cut never stalled that long.

    Args:
        t_s: ``N`` increasing sample times (s).
        depth_m: ``N`` cut depth (m); its running maximum is used (the depth reached).
    """
    t = np.asarray(t_s, dtype=np.float64)
    d = np.asarray(depth_m, dtype=np.float64)
    keep = np.isfinite(t) & np.isfinite(d)
    t, d = t[keep], d[keep]
    if t.size < 2:
        return None
    reached = np.maximum.accumulate(d)
    # For each start i, the last sample j whose depth is still within advance_m of the start;
    # [t_i, t_j] is a stall window when it is long enough. Both ends grow with i, so the windows
    # that overlap form runs; the last run's first start is the onset.
    last = np.searchsorted(reached, reached + advance_m, side="left") - 1
    starts = np.flatnonzero((t[last] - t) >= window_s - 1e-9)
    if starts.size == 0:
        return None
    breaks = np.flatnonzero(t[last[starts[:-1]]] < t[starts[1:]])
    return float(t[starts[breaks[-1] + 1] if breaks.size else starts[0]])


def _step_s(t: np.ndarray) -> float:
    """The sample period (s) of a record's times: their median step; 0 for one sample."""
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


@dataclass
class _Trial:
    """One loaded trial of a force-critical figure, with its marked instants (s from start)."""

    controller: str
    row: pd.Series
    record: TrialRecord | None
    note: str | None
    t: np.ndarray | None = None
    critical: np.ndarray | None = None
    stop_s: float | None = None
    stall_s: float | None = None
    sidecar: dict[str, np.ndarray] | None = None


def _load(campaign_dir: Path, row: pd.Series) -> tuple[TrialRecord | None, str | None]:
    """The trial's record, or None and why not."""
    from cutlab.logs.trial_mcap import read_trial

    rel = row.get("trial_file")
    if not isinstance(rel, str) or not rel:
        return None, "no trial file in the results"
    path = campaign_dir / rel
    if not path.exists():
        return None, f"trial log `{rel}` is missing"
    try:
        record, _ = read_trial(path)
    except InputError as exc:
        return None, f"trial log `{rel}` is unreadable ({exc})"
    return record, None


def _load_sidecar(campaign_dir: Path, row: pd.Series) -> dict[str, np.ndarray] | None:
    """The MPC sidecar ``<stem>.mpc.npz`` of a trial, if present and well formed."""
    rel = row.get("trial_file")
    if not isinstance(rel, str) or not rel.endswith(".mcap"):
        return None
    path = campaign_dir / (rel[: -len(".mcap")] + ".mpc.npz")
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            t_ns, predicted = np.asarray(z["t_ns"]), np.asarray(z["predicted"], dtype=np.float64)
    except (OSError, ValueError, KeyError):
        return None
    if predicted.ndim != 3 or predicted.shape[0] != t_ns.shape[0] or predicted.shape[2] != 3:
        return None
    return {"t_ns": t_ns, "predicted": predicted}


def _prepare(trial: _Trial, critical_force: float) -> None:
    """Times and critical instants of a loaded trial."""
    rec = trial.record
    assert rec is not None
    t0 = int(rec.t_ns[0]) if len(rec) else 0
    trial.t = (np.asarray(rec.t_ns, dtype=np.int64) - t0) * 1e-9
    trial.critical = np.linalg.norm(rec.force, axis=1) > critical_force
    outcome = str(trial.row.get("outcome", ""))
    stops = trial.row.get("protective_stops", 0)
    if len(rec) and (outcome == "protective_stop" or (pd.notna(stops) and int(stops) > 0)):
        # The supervisor stops the trial: its last sample is the stop instant.
        trial.stop_s = float(trial.t[-1])
    if "cut_depth" in rec.sim:
        trial.stall_s = stall_onset(trial.t, np.asarray(rec.sim["cut_depth"]).reshape(len(rec), -1)[:, 0])


# ------------------------------------------------------------------------------- figures


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=_DPI, metadata={"Software": None})
    return buf.getvalue()


def _new_figure(width: float, height: float) -> Any:
    # A bare Figure renders with Agg and touches no pyplot state (safe in worker threads).
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout="constrained")


def _rate_chart(summary: pd.DataFrame, objects: list[str], controllers: list[str], colors: dict[str, str],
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


def _mark(ax: Any, trial: _Trial) -> None:
    """Shade force-critical samples; lines at the protective stop and the stall onset."""
    assert trial.t is not None and trial.critical is not None
    if trial.critical.any():
        ax.fill_between(trial.t, 0, 1, where=trial.critical, step="mid", color="tab:red", alpha=0.15,
                        linewidth=0, transform=ax.get_xaxis_transform())
    if trial.stop_s is not None:
        ax.axvline(trial.stop_s, color="tab:red", lw=1.2)
    if trial.stall_s is not None:
        ax.axvline(trial.stall_s, color="tab:orange", lw=1.2, ls="--")


def _critical_figure(obj: str, seed: Any, trials: list[_Trial], critical_force: float,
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


def _overlay_prediction(ax: Any, trial: _Trial, table_height: float, control_rate: float) -> None:
    """The MPC's predicted Z at the critical instants (first critical sample, stop, stall onset)."""
    assert trial.sidecar is not None and trial.t is not None and trial.record is not None
    t0 = int(trial.record.t_ns[0])
    steps = (np.asarray(trial.sidecar["t_ns"], dtype=np.int64) - t0) * 1e-9
    predicted = trial.sidecar["predicted"]
    rig = trial.record.metadata.get("rig")
    if isinstance(rig, dict) and isinstance(rig.get("control_rate"), int | float) and rig["control_rate"] > 0:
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


def _potato_figure(seed: Any, trials: list[_Trial], table_height: float) -> bytes:
    """Two stacked panels (primary, baseline): knife Y and Z (mm) over time, same axes."""
    fig = _new_figure(8.0, 6.0)
    axes = fig.subplots(len(trials), 1, sharex=True, sharey=True, squeeze=False)[:, 0]
    for ax, trial in zip(axes, trials, strict=True):
        rate = _num(trial.row.get("cutting_rate_mm_s"))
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


# ------------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class _Context:
    """What every section needs."""

    campaign_dir: Path
    results: pd.DataFrame
    summary: pd.DataFrame
    objects: list[str]
    controllers: list[str]
    colors: dict[str, str]
    seen: dict[str, bool] | None
    primary: str
    baseline: str
    critical_force: float
    stop_force: float
    table_height: float
    control_rate: float


def _header(ctx: _Context, campaign: dict[str, Any]) -> list[Block]:
    run = campaign.get("run")
    if isinstance(run, dict):
        run = run.get("id") or run.get("run_id") or _compact(run)
    seeds = campaign.get("seeds")
    if seeds is None:
        seeds = sorted(ctx.results["seed"].unique().tolist())
    items = [f"Run: `{run if run is not None else 'unknown'}`",
             "Objects: " + ", ".join(f"`{o}`" for o in ctx.objects),
             "Seeds: " + _short(_compact(seeds)),
             "Controllers: " + ", ".join(f"`{c}`" for c in ctx.controllers)
             + f" (primary `{ctx.primary}`, baseline `{ctx.baseline}`)",
             f"Trials: {len(ctx.results)}"]
    for key in ("protocol", "versions"):
        if campaign.get(key):
            items.append(f"{key.capitalize()}: " + _short(_compact(campaign[key])))
    blocks: list[Block] = [("ul", items), ("h3", "Tuned parameters")]
    tuning = campaign.get("tuning")
    if isinstance(tuning, dict) and tuning:
        blocks.append(("ul", [f"`{k}`: " + _short(_compact(v)) for k, v in tuning.items()]))
    elif tuning:
        blocks.append(("p", _short(_compact(tuning))))
    else:
        blocks.append(("p", "None recorded."))
    return blocks


def _label(ctx: _Context, obj: str) -> str:
    return f"{obj} (unseen)" if ctx.seen is not None and not ctx.seen.get(obj, True) else obj


def _comparisons(ctx: _Context) -> dict[str, PairedComparison]:
    """Primary vs baseline cutting rate per class, paired by seed."""
    out = {}
    res = ctx.results
    for obj in ctx.objects:
        here = res[res["object"] == obj]
        a = here[here["controller"] == ctx.primary].set_index("seed")["cutting_rate_mm_s"]
        b = here[here["controller"] == ctx.baseline].set_index("seed")["cutting_rate_mm_s"]
        if len(a) and len(b):
            out[obj] = paired_difference(a, b, labels=(ctx.primary, ctx.baseline))
    return out


def _rate_section(ctx: _Context, comparisons: dict[str, PairedComparison]) -> tuple[list[Block], _Figure]:
    by_key = {(r.object, r.controller): r for r in ctx.summary.itertuples()}
    rows = []
    for obj in ctx.objects:
        cells = [_label(ctx, obj)]
        for ctrl in ctx.controllers:
            r = by_key.get((obj, ctrl))
            if r is None:
                cells.append("–")
                continue
            spread = f" ± {_num(r.rate_std_mm_s)}" if math.isfinite(r.rate_std_mm_s) else ""
            cells.append(f"{_num(r.rate_mean_mm_s)}{spread} ({r.completions}/{r.trials})")
        rows.append(cells)
    unseen = {o for o in ctx.objects if ctx.seen is not None and not ctx.seen.get(o, True)}
    fig = _Figure("figures/cutting-rate.png",
                  _rate_chart(ctx.summary, ctx.objects, ctx.controllers, ctx.colors, ctx.results, unseen),
                  "Cutting rate per object class and controller (error bars: std over trials; dots: "
                  "trials; k/n: completed trials; hatched: some trials incomplete"
                  + ("; starred: unseen class" if unseen else "") + ").")
    blocks: list[Block] = [
        ("h2", "Cutting rate"),
        ("p", "Cutting rate: the height cut through over the time from first contact to cut-through; a "
              "trial that does not cut through counts with the depth reached over its time in contact. "
              "Cells: mean ± std over trials (mm/s), completed/total trials."),
        ("table", ["class", *ctx.controllers], rows),
        ("fig", fig),
        ("h3", f"Paired comparison: `{ctx.primary}` vs `{ctx.baseline}`"),
    ]
    if not comparisons:
        blocks.append(("p", f"No class has trials of both `{ctx.primary}` and `{ctx.baseline}`; "
                            "nothing to compare."))
        return blocks, fig
    blocks.append(("p", f"Differences `{ctx.primary}` − `{ctx.baseline}` of the cutting rate (mm/s), "
                        "paired by seed: mean, 95% percentile bootstrap interval of the mean, two-sided "
                        "Wilcoxon signed-rank p (exact for small samples; – for fewer than two pairs or "
                        "no non-zero difference). With n pairs the smallest two-sided p is 2/2^n "
                        "(0.25 for 3 seeds, 0.0625 for 5)."))
    table, statements = [], []
    for obj, c in comparisons.items():
        clear = "–" if c.n < 2 else ("yes" if c.ci_excludes_zero else "no")
        table.append([_label(ctx, obj), c.n, _num(c.mean_diff, "+.2f"),
                      f"[{_num(c.ci_low, '+.2f')}, {_num(c.ci_high, '+.2f')}]", _p(c.wilcoxon_p),
                      c.better or "tie", clear])
        if c.better is None:
            statements.append(f"**{obj}**: no difference in mean cutting rate over {c.n} seed(s).")
            continue
        other = ctx.baseline if c.better == ctx.primary else ctx.primary
        head = f"**{obj}**: `{c.better}` cut faster than `{other}` by {abs(c.mean_diff):.2f} mm/s"
        if c.n < 2:
            statements.append(f"{head} on the one paired seed (no interval or test from one pair).")
            continue
        verdict = ("the interval excludes zero" if c.ci_excludes_zero else
                   "the interval includes zero, so the difference is not clear at this sample size")
        statements.append(f"{head} on average over {c.n} seeds (95% CI [{_num(c.ci_low, '+.2f')}, "
                          f"{_num(c.ci_high, '+.2f')}]; {verdict}; Wilcoxon p = {_p(c.wilcoxon_p)}).")
    blocks += [("table", ["class", "pairs", "mean diff (mm/s)", "95% CI", "Wilcoxon p", "faster",
                          "CI excludes 0"], table),
               ("ul", statements)]
    return blocks, fig


def _details(ctx: _Context) -> list[Block]:
    rows = [[_label(ctx, r.object), r.controller, r.trials, r.completions, _num(r.rate_mean_completed_mm_s),
             _num(r.cut_time_mean_s), _num(r.peak_force_max_n, ".1f"), r.protective_stops,
             _num(r.critical_time_mean_s), _num(r.latency_p50_ms, ".1f"), _num(r.latency_p99_ms, ".1f")]
            for r in ctx.summary.itertuples()]
    return [("h3", "Per class and controller"),
            ("table", ["class", "controller", "trials", "completed", "rate, completed only (mm/s)",
                       "cut time (s)", "peak |F_s| (N)", "protective stops", "critical time (s)",
                       "MPC latency p50 (ms)", "p99 (ms)"], rows),
            ("p", "Rate over completed trials only; cut time: mean over completed trials; peak force: "
                  "maximum over trials; critical time: mean time with |F_s| above "
                  f"{ctx.critical_force:g} N; latencies: medians over trials of each trial's percentile.")]


def _seen_section(ctx: _Context) -> list[Block]:
    blocks: list[Block] = [("h2", "Seen and unseen classes")]
    if ctx.seen is None:
        return [*blocks, ("p", "The results have no `seen` column: the split is unknown.")]
    seen = [o for o in ctx.objects if ctx.seen.get(o, True)]
    unseen = [o for o in ctx.objects if not ctx.seen.get(o, True)]
    blocks.append(("p", "Seen (in the run's training data): " + (", ".join(seen) or "none")
                   + ". Unseen: " + (", ".join(unseen) or "none")
                   + ". Cells: mean over classes of the per-class mean cutting rate (mm/s), "
                     "each class weighted equally; trials in brackets."))
    means = ctx.summary.set_index(["object", "controller"])
    rows = []
    for ctrl in ctx.controllers:
        cells: list[Any] = [ctrl]
        for group in (seen, unseen):
            keys = [(o, ctrl) for o in group if (o, ctrl) in means.index]
            if not keys:
                cells.append("–")
                continue
            sub = means.loc[keys]
            cells.append(f"{_num(sub['rate_mean_mm_s'].mean())} ({int(sub['trials'].sum())})")
        rows.append(cells)
    blocks.append(("table", ["controller", "seen classes", "unseen classes"], rows))
    return blocks


def _events(ctx: _Context, here: pd.DataFrame) -> pd.Series:
    """Trials that stalled, were stopped or reached the stop force."""
    outcome = here.get("outcome", pd.Series("", index=here.index)).astype(str)
    stops = here.get("protective_stops", pd.Series(0, index=here.index)).fillna(0)
    peak = here.get("peak_force_n", pd.Series(np.nan, index=here.index)).astype(float)
    return (outcome == "time_limit") | (outcome == "protective_stop") | (stops > 0) | (peak >= ctx.stop_force)


def _critical_classes(ctx: _Context) -> list[str]:
    out = [FORCE_CRITICAL_CLASS] if FORCE_CRITICAL_CLASS in ctx.objects else []
    for obj in ctx.objects:
        here = ctx.results[ctx.results["object"] == obj]
        if obj not in out and _events(ctx, here).any():
            out.append(obj)
    return out


def _pair_seed(ctx: _Context, here: pd.DataFrame) -> Any:
    """The first seed with both primary and baseline trials (else the first seed)."""
    seeds = sorted(here["seed"].unique().tolist())
    both = [s for s in seeds
            if {ctx.primary, ctx.baseline} <= set(here[here["seed"] == s]["controller"])]
    return (both or seeds)[0]


def _trials_of(ctx: _Context, here: pd.DataFrame, seed: Any, controllers: list[str],
               sidecars: bool) -> list[_Trial]:
    out = []
    for ctrl in controllers:
        rows = here[(here["seed"] == seed) & (here["controller"] == ctrl)]
        if rows.empty:
            continue
        row = rows.iloc[0]
        record, note = _load(ctx.campaign_dir, row)
        trial = _Trial(ctrl, row, record, note)
        if record is not None:
            _prepare(trial, ctx.critical_force)
            if sidecars:
                trial.sidecar = _load_sidecar(ctx.campaign_dir, row)
        out.append(trial)
    return out


def _critical_section(ctx: _Context) -> tuple[list[Block], list[_Figure]]:
    blocks: list[Block] = [("h2", "Force-critical points")]
    classes = _critical_classes(ctx)
    if not classes:
        return [*blocks, ("p", f"No `{FORCE_CRITICAL_CLASS}` trials, and no trial stalled, was stopped or "
                               f"reached {ctx.stop_force:g} N.")], []
    blocks.append(("p", f"Classes: `{FORCE_CRITICAL_CLASS}` when present, and every class in which a "
                        f"trial stalled (time limit), was stopped or reached the stop force "
                        f"({ctx.stop_force:g} N). Force-critical: |F_s| > {ctx.critical_force:g} N. Stall "
                        f"onset: start of the last window of at least {STALL_WINDOW_S:g} s in which the cut "
                        f"depth advanced less than {1e3 * STALL_ADVANCE_M:g} mm."))
    figures = []
    for obj in classes:
        here = ctx.results[ctx.results["object"] == obj]
        blocks.append(("h3", _label(ctx, obj)))
        rows = []
        for ctrl in ctx.controllers:
            sub = here[here["controller"] == ctrl]
            if sub.empty:
                continue
            outcome = sub.get("outcome", pd.Series("", index=sub.index)).astype(str)
            stops = sub.get("protective_stops", pd.Series(0, index=sub.index)).fillna(0)
            crit = sub.get("critical_time_s", pd.Series(np.nan, index=sub.index)).astype(float)
            peak = sub.get("peak_force_n", pd.Series(np.nan, index=sub.index)).astype(float)
            rows.append([ctrl, len(sub), int(stops.sum()), int((outcome == "time_limit").sum()),
                         int((peak >= ctx.stop_force).sum()), _num(crit.mean()), _num(crit.sum()),
                         _num(peak.max(), ".1f")])
        blocks.append(("table", ["controller", "trials", "protective stops", "stalls (time limit)",
                                 f"trials ≥ {ctx.stop_force:g} N", "critical time, mean (s)",
                                 "critical time, total (s)", "peak |F_s| (N)"], rows))
        events = here[_events(ctx, here)]
        if not events.empty:
            seed = sorted(events["seed"].unique().tolist())[0]
            first = events[events["seed"] == seed]["controller"].tolist()
            why = f"the first seed where a trial of {', '.join(f'`{c}`' for c in first)} stalled or " \
                  "hit the force limit"
        else:
            seed, first = _pair_seed(ctx, here), []
            why = "no trial stalled or hit the force limit; the first seed with both controllers"
        show = [c for c in ctx.controllers if c in (ctx.primary, ctx.baseline) or c in first]
        trials = _trials_of(ctx, here, seed, show, sidecars=True)
        blocks.append(("p", f"Representative seed {seed} ({why})."))
        loaded = [t for t in trials if t.record is not None]
        for t in trials:
            if t.record is None:
                blocks.append(("p", f"`{t.controller}`, seed {seed}: {t.note}; not shown."))
        if loaded:
            png = _critical_figure(obj, seed, trials, ctx.critical_force, ctx.table_height, ctx.control_rate)
            fig = _Figure(f"figures/force-critical-{_slug(obj)}.png", png,
                          f"{obj}, seed {seed}: reference force F_r, knife position and measured force F_s "
                          f"(Y, Z, |F_s|); shaded: |F_s| > {ctx.critical_force:g} N; solid red line: "
                          "protective stop; dashed orange: stall onset.")
            figures.append(fig)
            blocks.append(("fig", fig))
            instants = []
            for t in loaded:
                assert t.t is not None and t.critical is not None
                first_crit = _num(t.t[np.argmax(t.critical)]) if t.critical.any() else "–"
                instants.append([t.controller, str(t.row.get("outcome", "?")),
                                 int(t.row.get("protective_stops", 0) or 0),
                                 _num(float(t.critical.sum()) * _step_s(t.t)), first_crit,
                                 _num(t.stop_s), _num(t.stall_s)])
            blocks.append(("table", ["controller", "outcome", "protective stops", "critical time (s)",
                                     "first critical (s)", "protective stop (s)", "stall onset (s)"],
                           instants))
        elif trials:
            blocks.append(("p", "No trial log of this seed could be read: no figure."))
    return blocks, figures


def _potato_section(ctx: _Context) -> tuple[list[Block], list[_Figure]]:
    blocks: list[Block] = [("h2", f"Potato: `{ctx.primary}` vs `{ctx.baseline}`")]
    if POTATO_CLASS not in ctx.objects:
        return [*blocks, ("p", "No potato trials in this campaign: figure skipped.")], []
    here = ctx.results[ctx.results["object"] == POTATO_CLASS]
    seed = _pair_seed(ctx, here)
    trials = _trials_of(ctx, here, seed, [c for c in (ctx.primary, ctx.baseline) if c in ctx.controllers],
                        sidecars=False)
    for t in trials:
        if t.record is None:
            blocks.append(("p", f"`{t.controller}`, seed {seed}: {t.note}."))
    if not any(t.record is not None for t in trials):
        return [*blocks, ("p", "No potato trial log could be read: figure skipped.")], []
    panels = ", ".join(f"{where} `{t.controller}`"
                       for where, t in zip(("top", "bottom"), trials, strict=False))
    fig = _Figure("figures/potato-positions.png", _potato_figure(seed, trials, ctx.table_height),
                  f"Potato, seed {seed}: knife Y and Z (mm above the table) over time; {panels}.")
    return [*blocks, ("fig", fig)], [fig]


# ------------------------------------------------------------------------------- entry point


def _check(results: pd.DataFrame) -> pd.DataFrame:
    missing = [c for c in _COLUMNS if c not in results.columns]
    if missing:
        raise InputError(f"results: missing columns {missing}")
    dup = results.duplicated(["object", "controller", "seed"])
    if dup.any():
        first = results[dup].iloc[0]
        raise InputError(f"results: more than one trial of ({first['object']}, {first['controller']}, "
                         f"seed {first['seed']})")
    out = results.copy()
    out["object"] = out["object"].astype(str)
    out["controller"] = out["controller"].astype(str)
    return out


def _rig_value(campaign: dict[str, Any], key: str, default: float) -> float:
    rig = campaign.get("rig") or {}
    value = rig.get(key, default) if isinstance(rig, dict) else default
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"campaign: rig.{key} must be a number, got {value!r}") from None


def write_report(campaign_dir: Path, results: pd.DataFrame, campaign: dict[str, Any], *,
                 baseline: str = "baseline", primary: str = "mpc") -> dict[str, Any]:
    """Write ``report.md``, ``report.html`` and ``figures/*.png`` of a campaign, atomically.

    Args:
        campaign_dir: the campaign folder; ``results.trial_file`` paths are relative to it.
        results: one row per trial (the ``results.parquet`` columns; ``object``, ``controller``,
            ``seed``, ``completed`` and ``cutting_rate_mm_s`` are required, the rest optional).
        campaign: the ``campaign.json`` dict: ``id``/``name``, ``run``, ``objects``, ``seeds``,
            ``controllers``, ``tuning`` (any JSON), ``rig`` (``critical_force``, ``stop_force``,
            ``table_height``, ``control_rate``), ``protocol``, ``versions``; all optional.
        baseline, primary: the two controllers of the paired comparison (cutting rate,
            ``primary - baseline``, paired by seed).

    Returns:
        ``{"markdown": Path, "html": Path, "figures": [Path], "faster": {object: controller or
        None}, "comparisons": {object: PairedComparison}}``; ``faster`` names, per class with
        both controllers, the one with the higher mean cutting rate over the paired seeds.

    Raises:
        InputError: a required column is missing, a (object, controller, seed) repeats, or a rig
            threshold is not a number.
    """
    campaign_dir = Path(campaign_dir)
    results = _check(results)
    objects = _ordered(_names(campaign.get("objects")), results["object"].tolist())
    controllers = _ordered(_names(campaign.get("controllers")), results["controller"].tolist())
    summary = summarise(results)
    order = summary["object"].map(objects.index) * len(controllers) + summary["controller"].map(
        controllers.index)
    summary = summary.iloc[np.argsort(order.to_numpy(), kind="stable")].reset_index(drop=True)
    seen = None
    if "seen" in results.columns:
        seen = {o: bool(results.loc[results["object"] == o, "seen"].astype(bool).any()) for o in objects}
    ctx = _Context(
        campaign_dir=campaign_dir, results=results, summary=summary, objects=objects,
        controllers=controllers,
        colors={c: _PALETTE[i % len(_PALETTE)] for i, c in enumerate(controllers)}, seen=seen,
        primary=primary, baseline=baseline,
        critical_force=_rig_value(campaign, "critical_force", CRITICAL_FORCE_N),
        stop_force=_rig_value(campaign, "stop_force", STOP_FORCE_N),
        table_height=_rig_value(campaign, "table_height", 0.0),
        control_rate=_rig_value(campaign, "control_rate", 100.0),
    )
    cid = campaign.get("id") or campaign.get("campaign_id") or campaign_dir.name
    title = f"Evaluation campaign `{cid}`" + (f": {campaign['name']}" if campaign.get("name") else "")
    figures: list[_Figure] = []
    comparisons: dict[str, PairedComparison] = {}
    blocks = _header(ctx, campaign)
    if results.empty:
        blocks.append(("p", "The campaign has no trials."))
    else:
        comparisons = _comparisons(ctx)
        rate_blocks, rate_fig = _rate_section(ctx, comparisons)
        critical_blocks, critical_figs = _critical_section(ctx)
        potato_blocks, potato_figs = _potato_section(ctx)
        blocks += rate_blocks + _details(ctx) + _seen_section(ctx) + critical_blocks + potato_blocks
        figures = [rate_fig, *critical_figs, *potato_figs]

    folder = campaign_dir / "figures"
    written = []
    for fig in figures:
        path = campaign_dir / fig.rel
        write_bytes_atomic(path, fig.png)
        written.append(path)
    if folder.is_dir():  # figures of an earlier report of this campaign that this one does not have
        for pattern in _OWN_FIGURES:
            for stale in folder.glob(pattern):
                if stale not in written:
                    stale.unlink()
    md_path, html_path = campaign_dir / "report.md", campaign_dir / "report.html"
    write_text_atomic(md_path, _markdown(title, blocks))
    write_text_atomic(html_path, _html(title, blocks))
    return {"markdown": md_path, "html": html_path, "figures": written,
            "faster": {obj: c.better for obj, c in comparisons.items()}, "comparisons": comparisons}
