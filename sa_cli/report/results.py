"""A results section from a :class:`sa_cli.study.analysis.StudyResults`: APA lines, tables, figures, HTML.

Numbers are formatted the way a paper prints them (APA 7): p to three decimals without the leading
zero ("p = .047", "p < .001"), statistics bounded by 1 (ηp², ε, W, r) without the leading zero,
F / t / χ² to two decimals. An ANOVA line gives the uncorrected F test with partial η² and the
Greenhouse–Geisser ε; when Mauchly's test rejects sphericity (p < .05) or cannot be computed, the
Greenhouse–Geisser corrected p is given beside it ("GG-corrected p = ...").

Figures are built with matplotlib's object API (no pyplot state) and saved with
:func:`sa_cli.report.figures.save_figure`: per metric, a box per condition of the subject × condition
values with every subject's values joined by a line (within-subject), and the learning effect over
blocks (mean ± 95 % CI per block and condition); every panel states n.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from sa_cli.errors import SaError
from sa_cli.report.figures import save_figure

# ----------------------------------------------------------------------------------------------
# APA formatting


def _finite(v: Any) -> bool:
    try:
        return v is not None and bool(np.isfinite(float(v)))
    except (TypeError, ValueError):
        return False


def fmt_p(p: Any, name: str = "p") -> str:
    """``p = .047``, ``p < .001``, ``p > .999``; "p = n/a" when not computed."""
    if not _finite(p):
        return f"{name} = n/a"
    p = float(p)
    if p < 0.001:
        return f"{name} < .001"
    if p > 0.999:
        return f"{name} > .999"
    return f"{name} = {p:.3f}".replace("0.", ".", 1)


def p_value(p: Any) -> str:
    """A p-value alone, as a table cell: ``.047``, ``< .001``, ``> .999``, ``n/a``."""
    text = fmt_p(p)
    return text.split(" = ", 1)[1] if " = " in text else text[2:]


def fmt_unit(v: Any, digits: int = 2) -> str:
    """A statistic bounded by 1 without its leading zero: ``.46``, ``-.31``, ``1.00``."""
    if not _finite(v):
        return "n/a"
    s = f"{float(v):.{digits}f}"
    return s.replace("0.", ".", 1) if s.lstrip("-").startswith("0.") else s


def fmt_num(v: Any, digits: int = 2) -> str:
    """A number to ``digits`` decimals ("n/a" when not finite)."""
    return f"{float(v):.{digits}f}" if _finite(v) else "n/a"


def _df(v: Any) -> str:
    v = float(v)
    return f"{int(v)}" if v.is_integer() else f"{v:.2f}"


def apa_anova(row: Mapping[str, Any], alpha: float = 0.05) -> str:
    """One ANOVA effect as an APA line, e.g. ``F(2, 10) = 4.21, p = .047, ηp² = .46, GG ε = .82``."""
    if not _finite(row.get("F")):
        return f"F({_df(row['df1'])}, {_df(row['df2']) if _finite(row.get('df2')) else '–'}) not computed"
    if not _finite(row.get("df2")):  # mixed model: Wald χ²
        chi2 = float(row["F"]) * float(row["df1"])
        return f"Wald χ²({_df(row['df1'])}) = {chi2:.2f}, {fmt_p(row['p_unc'])} (linear mixed model)"
    line = (f"F({_df(row['df1'])}, {_df(row['df2'])}) = {float(row['F']):.2f}, {fmt_p(row['p_unc'])}, "
            f"ηp² = {fmt_unit(row['np2'])}")
    if _finite(row.get("eps")) and float(row["df1"]) > 1:
        line += f", GG ε = {fmt_unit(row['eps'])}"
        sph = row.get("sphericity_p")
        if sph is None or not _finite(sph) or float(sph) < alpha:
            why = "sphericity undefined" if not _finite(sph) else \
                f"Mauchly W = {fmt_unit(row['sphericity_W'])}, {fmt_p(sph)}"
            line += f" ({why}; GG-corrected {fmt_p(row['p_gg'])})"
    return line


def apa_friedman(rec: Mapping[str, Any] | None) -> str:
    """``χ²(2) = 7.00, p = .030, Kendall's W = .58``."""
    if not rec:
        return "not computed"
    if not _finite(rec.get("chi2")):
        return f"χ²({_df(rec['df'])}) not computed: {rec.get('note') or 'no variance'}"
    return (f"χ²({_df(rec['df'])}) = {float(rec['chi2']):.2f}, {fmt_p(rec['p'])}, "
            f"Kendall's W = {fmt_unit(rec['kendall_w'])}")


def apa_t(row: Mapping[str, Any]) -> str:
    """``t(5) = 3.10, p = .027, Holm p = .054, d_z = 1.27, 95% CI [0.52, 2.10]``."""
    if not _finite(row.get("t")):
        return f"t({_df(row['df'])}) not computed: {row.get('note') or 'no variance'}"
    adj = str(row.get("p_adjust", ""))
    corr = f", {adj.capitalize()} {fmt_p(row['p_corr'])}" if adj and adj != "none" else ""
    return (f"t({_df(row['df'])}) = {float(row['t']):.2f}, {fmt_p(row['p_unc'])}{corr}, "
            f"d_z = {fmt_num(row['cohen_dz'])}, g = {fmt_num(row['hedges_g'])}, "
            f"95% CI [{fmt_num(row['ci95_low'])}, {fmt_num(row['ci95_high'])}]")


def apa_wilcoxon(row: Mapping[str, Any]) -> str:
    """``W = 0.0, p = .031, Holm p = .094, r_rb = 1.00``."""
    if not _finite(row.get("W")):
        return f"not computed: {row.get('note') or 'no variance'}"
    adj = str(row.get("p_adjust", ""))
    corr = f", {adj.capitalize()} {fmt_p(row['p_corr'])}" if adj and adj != "none" else ""
    return f"W = {float(row['W']):.1f}, {fmt_p(row['p_unc'])}{corr}, r_rb = {fmt_unit(row['rbc'])}"


# ----------------------------------------------------------------------------------------------
# figures


_PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]


def _label(metric: str, unit: str) -> str:
    return f"{metric} ({unit})" if unit else metric


def _grid(n: int, width: float, height: float) -> tuple[Figure, list[Any]]:
    cols = min(n, 4)
    rows = -(-n // cols)
    fig = Figure(figsize=(width * cols, height * rows))
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n)]
    fig.subplots_adjust(left=0.08 / cols * 2.2, right=0.98, bottom=0.16 / rows * 1.2, top=1 - 0.1 / rows,
                        wspace=0.45, hspace=0.55)
    return fig, axes


def panel_within(ax: Any, cells: pd.DataFrame, metric: str, factor: str, subject: str, levels: Sequence[str],
                 unit: str = "") -> None:
    """One panel: box per level of the subject × level values, each subject's values joined by a line."""
    per = cells.groupby([subject, factor], observed=True)[metric].mean().unstack(factor)
    per = per.reindex(columns=[lv for lv in levels if lv in per.columns])
    data = [per[c].dropna().to_numpy(float) for c in per.columns]
    x = np.arange(1, len(per.columns) + 1)
    ax.boxplot(data, positions=x, widths=0.5, showfliers=False, medianprops={"color": "#222"},
               patch_artist=True, boxprops={"facecolor": "#e8eef7", "edgecolor": "#556"})
    for i, (_, row) in enumerate(per.iterrows()):
        ax.plot(x, row.to_numpy(float), "-o", color=_PALETTE[i % len(_PALETTE)], alpha=0.75, lw=1, ms=3.5)
    ax.set_xticks(x, [f"{c}\nn = {len(d)}" for c, d in zip(per.columns, data, strict=True)], fontsize=8)
    ax.set_ylabel(_label(metric, unit), fontsize=8)
    ax.set_title(f"{metric} ({per.shape[0]} subjects, one line each)", fontsize=8)
    ax.tick_params(axis="y", labelsize=7)
    ax.grid(axis="y", alpha=0.3)


def panel_blocks(ax: Any, blocks: pd.DataFrame, metric: str, block: str, factor: str, levels: Sequence[str],
                 unit: str = "", legend: bool = True) -> None:
    """One panel of the learning effect: mean ± 95 % CI over subjects per block, a line per level."""
    order = list(dict.fromkeys(blocks[block].astype(str)))
    xs = {b: i for i, b in enumerate(order)}
    present = set(blocks[factor].astype(str))
    for j, lv in enumerate([lv for lv in levels if lv in present]):
        part = blocks[blocks[factor].astype(str) == lv]
        x = np.array([xs[str(b)] for b in part[block]], float) + (j - 1) * 0.05
        y = part["mean"].to_numpy(float)
        lo, hi = part["ci95_low"].to_numpy(float), part["ci95_high"].to_numpy(float)
        err = np.nan_to_num(np.vstack([y - lo, hi - y]))
        ax.errorbar(x, y, yerr=err, fmt="-o", capsize=3, color=_PALETTE[j % len(_PALETTE)], ms=4,
                    label=f"{lv} (n = {'/'.join(str(int(n)) for n in part['n'])})")
    ax.set_xticks(range(len(order)), order, fontsize=8)
    ax.set_xlabel(block, fontsize=8)
    ax.set_ylabel(_label(metric, unit), fontsize=8)
    ax.set_title(f"{metric}: mean ± 95% CI per {block}", fontsize=8)
    ax.tick_params(axis="y", labelsize=7)
    if legend:
        ax.legend(fontsize=6, frameon=False)
    ax.grid(axis="y", alpha=0.3)


def fig_within(cells: pd.DataFrame, metrics: Sequence[tuple[str, str]], factor: str, subject: str,
               levels: Sequence[str]) -> Figure:
    """Per metric (name, unit) a panel of :func:`panel_within`."""
    fig, axes = _grid(len(metrics), 3.0, 3.2)
    for ax, (m, unit) in zip(axes, metrics, strict=True):
        panel_within(ax, cells, m, factor, subject, levels, unit)
    return fig


def fig_blocks(blocks: Mapping[str, pd.DataFrame], units: Mapping[str, str], block: str, factor: str,
               levels: Sequence[str]) -> Figure:
    """Per metric a panel of :func:`panel_blocks` (``blocks``: metric → descriptives per block × level)."""
    fig, axes = _grid(len(blocks), 3.0, 3.0)
    for ax, (m, table) in zip(axes, blocks.items(), strict=True):
        panel_blocks(ax, table, m, block, factor, levels, units.get(m, ""))
    return fig


def fig_likert(table: pd.DataFrame, items: Sequence[str], factor: str, levels: Sequence[str],
               scale: Sequence[str]) -> Figure:
    """Stacked answer shares per item × level (every response counted; n per bar)."""
    k = len(scale)
    colors = [_diverging(i, k) for i in range(k)]
    rows = [(item, lv) for item in items for lv in levels]
    height = 1.2 + 0.22 * len(rows)
    fig = Figure(figsize=(8.0, height))
    fig.subplots_adjust(left=0.28, right=0.98, top=1 - 0.55 / height, bottom=0.5 / height)
    ax = fig.add_subplot()
    y = np.arange(len(rows))[::-1]
    shares = np.zeros((len(rows), k))
    labels = []
    fac = table[factor].astype(str).to_numpy()
    for r, (item, lv) in enumerate(rows):
        v = table[item].to_numpy(float)[fac == lv]
        v = v[np.isfinite(v)]
        counts = np.bincount(np.clip(v.astype(int) - 1, 0, k - 1), minlength=k).astype(float)
        shares[r] = counts / counts.sum() if counts.sum() else counts
        labels.append(f"{item} · {lv} (n = {len(v)})")
    left = np.zeros(len(rows))
    for i in range(k):
        ax.barh(y, shares[:, i], left=left, color=colors[i], height=0.8, label=scale[i])
        left += shares[:, i]
    ax.set_yticks(y, labels, fontsize=6)
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of responses")
    ax.legend(fontsize=6, ncols=k, loc="lower center", bbox_to_anchor=(0.4, 1.0), frameon=False,
              handlelength=1.2, columnspacing=0.8)
    return fig


def _diverging(i: int, k: int) -> str:
    """Colour i of k on a red – light grey – blue scale (disagree → agree)."""
    t = i / max(k - 1, 1)
    red, mid, blue = np.array([202, 0, 32]), np.array([230, 230, 230]), np.array([5, 113, 176])
    c = red + (mid - red) * (t / 0.5) if t < 0.5 else mid + (blue - mid) * ((t - 0.5) / 0.5)
    return "#" + "".join(f"{int(round(v)):02x}" for v in c)


# ----------------------------------------------------------------------------------------------
# tables and HTML


def descriptives_table(desc: pd.DataFrame, digits: int = 2) -> pd.DataFrame:
    """The descriptives as a paper prints them: n, M, SD, 95% CI, Mdn, IQR."""
    keys = [c for c in desc.columns if c not in ("n_trials", "n", "mean", "sd", "se", "ci95_low", "ci95_high",
                                                  "median", "q1", "q3", "iqr", "min", "max")]
    out = desc[keys].copy()
    if "n_trials" in desc.columns:
        out["trials"] = desc["n_trials"]
    out["n"] = desc["n"]
    out["M"] = desc["mean"].map(lambda v: fmt_num(v, digits))
    out["SD"] = desc["sd"].map(lambda v: fmt_num(v, digits))
    out["95% CI"] = [f"[{fmt_num(a, digits)}, {fmt_num(b, digits)}]" for a, b in
                     zip(desc["ci95_low"], desc["ci95_high"], strict=True)]
    out["Mdn"] = desc["median"].map(lambda v: fmt_num(v, digits))
    out["IQR"] = [f"{fmt_num(i, digits)} [{fmt_num(a, digits)}, {fmt_num(b, digits)}]" for i, a, b in
                  zip(desc["iqr"], desc["q1"], desc["q3"], strict=True)]
    return out


def posthoc_table(post: pd.DataFrame | None, wil: pd.DataFrame | None) -> pd.DataFrame:
    """One row per pair: the paired t-test with effect sizes and CI, and the Wilcoxon test beside it."""
    rows = []
    pairs = post if post is not None else wil
    if pairs is None:
        return pd.DataFrame()
    for i, r in pairs.reset_index(drop=True).iterrows():
        row: dict[str, Any] = {"pair": f"{r['a']} – {r['b']}"}
        if post is not None:
            p = post.iloc[i]
            row.update({"M diff": fmt_num(p["diff"]), "95% CI": f"[{fmt_num(p['ci95_low'])}, "
                        f"{fmt_num(p['ci95_high'])}]", "t": fmt_num(p["t"]), "df": _df(p["df"]),
                        "p": p_value(p["p_unc"]), f"p ({p['p_adjust']})": p_value(p["p_corr"]),
                        "d_z": fmt_num(p["cohen_dz"]), "g": fmt_num(p["hedges_g"])})
        if wil is not None:
            w = wil.iloc[i]
            row.update({"W": fmt_num(w["W"], 1), "p (W)": p_value(w["p_unc"]),
                        f"p (W, {w['p_adjust']})": p_value(w["p_corr"]),
                        "r_rb": fmt_unit(w["rbc"])})
        notes = [str(x["note"]) for x in ((post.iloc[i] if post is not None else None),
                                          (wil.iloc[i] if wil is not None else None)) if x is not None and x["note"]]
        row["note"] = "; ".join(dict.fromkeys(notes))
        rows.append(row)
    return pd.DataFrame(rows)


CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1100px;color:#222;
 padding:0 1em;line-height:1.4}
h1{font-size:1.5em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}h3{margin-top:1.4em}
table.tbl{border-collapse:collapse;font-size:.82em;margin:.5em 0}
table.tbl th,table.tbl td{border:1px solid #ddd;padding:2px 7px;text-align:right}
table.tbl th{background:#f4f4f4}table.tbl td:first-child{text-align:left}
p.apa{font-family:Georgia,serif;margin:.3em 0 .3em 1em}.warn{background:#fff5d6;padding:.3em .6em;font-size:.85em}
figure{display:inline-block;margin:.5em 1em .5em 0;vertical-align:top}figure img{max-width:520px;border:1px solid #eee}
figcaption{font-size:.8em;color:#555;max-width:520px}.note{font-size:.85em;color:#666}
"""


def _tbl(df: pd.DataFrame) -> str:
    return df.to_html(index=False, na_rep="–", border=0, classes="tbl", escape=True)


def _img(path: Path, caption: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return (f"<figure><img alt='{html.escape(path.stem)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{html.escape(caption)} (figures/{html.escape(path.name)})</figcaption></figure>")


def metric_section(res: Any, factor: str, figures: Sequence[tuple[Path, str]], unit: str = "",
                   description: str = "", aggregate: str = "mean", posthoc: str = "holm") -> str:
    """The HTML of one metric: descriptives, APA lines, post-hoc table, warnings, figures."""
    e = html.escape
    parts = [f"<h3 id='m-{e(res.name)}'>{e(res.name)}{' (' + e(unit) + ')' if unit else ''}</h3>"]
    if description:
        parts.append(f"<p class='note'>{e(description)}</p>")
    parts.append(f"<p class='note'>Descriptives of the subject × cell {e(aggregate)}s (n = subjects; trials = "
                 "trials with a value).</p>")
    parts.append(_tbl(descriptives_table(res.descriptives)))
    if res.anova is not None and not res.anova.empty:
        for _, r in res.anova.iterrows():
            parts.append(f"<p class='apa'><b>{e(str(r['effect']))}</b>: {e(apa_anova(r.to_dict()))} "
                         f"<span class='note'>({e(str(r['test']))}; n = {int(r['n_subjects'])})</span></p>")
    if res.friedman is not None:
        parts.append(f"<p class='apa'><b>Friedman</b> ({e(factor)}): {e(apa_friedman(res.friedman))} "
                     f"<span class='note'>(n = {res.friedman['n']})</span></p>")
    table = posthoc_table(res.posthoc, res.wilcoxon)
    if not table.empty:
        parts.append(f"<p class='note'>Pairwise comparisons of {e(factor)} ({e(posthoc)} correction over the "
                     "pairs): paired t-test with the mean difference and its 95% CI, Cohen's d_z and Hedges' g; "
                     "Wilcoxon signed-rank (scipy: zero differences dropped, ties share average ranks, normal "
                     "approximation with tie and continuity correction when any tie or zero) with the "
                     "rank-biserial r.</p>")
        parts.append(_tbl(table))
    for w in res.warnings:
        parts.append(f"<p class='warn'>⚠ {e(w)}</p>")
    for path, caption in figures:
        parts.append(_img(path, caption))
    return "\n".join(parts)


def page(title: str, body: Sequence[str]) -> str:
    """A self-contained HTML page."""
    return (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{CSS}</style></head><body>" + "\n".join(body) + "</body></html>\n")


@dataclass(frozen=True)
class FigureJob:
    """One figure to draw (picklable: run by worker processes) and where its files go."""

    kind: str  # "within", "blocks" or "likert"
    args: tuple
    fig_dir: Path
    stem: str
    caption: str
    formats: tuple[str, ...] = ("png",)

    @property
    def png(self) -> Path:
        return self.fig_dir / f"{self.stem}.png"


def render(job: FigureJob) -> list[Path]:
    """Draw and save one :class:`FigureJob` (PNG first); returns the paths written."""
    draw: dict[str, Callable[..., Figure]] = {"within": fig_within, "blocks": fig_blocks, "likert": fig_likert}
    fig = draw[job.kind](*job.args)
    return save_figure(fig, job.fig_dir, job.stem, force=True, formats=job.formats)


#: One chapter or example figure of `sa report`: ``(fig_dir, name, func, args)``; ``func(*args)`` builds it.
FigureTask = tuple[Path, str, Callable[..., object], tuple[object, ...]]


def render_task(fig_dir: Path, name: str, func: Callable[..., object], args: tuple[object, ...]
                ) -> tuple[str, list[Path], str]:
    """Build one figure and write its PNG and SVG: ``(name, paths, "")``, ``(name, [], "")`` when ``func`` drew
    nothing, or ``(name, [], why)`` when its data did not allow it."""
    try:
        fig = func(*args)
    except (KeyError, ValueError, IndexError, SaError) as exc:
        return name, [], f"{name}: {exc}"
    if fig is None:
        return name, [], ""
    assert isinstance(fig, Figure)
    return name, save_figure(fig, fig_dir, name, force=True), ""


def render_item(item: FigureTask | FigureJob) -> tuple[str, list[Path], str]:
    """One figure of `sa report`'s worker pool: a :data:`FigureTask` (:func:`render_task`) or a
    :class:`FigureJob` (:func:`render`; its errors propagate). Lives here, not in `sa_cli.report.html`, so that a
    spawned worker imports matplotlib and pandas but not the statistics (scipy) the report's tables need."""
    if isinstance(item, FigureJob):
        return item.stem, render(item), ""
    return render_task(*item)


def figure_jobs(results: Any, units: Mapping[str, str], levels: Sequence[str], fig_dir: Path, stem: str,
                formats: Sequence[str] = ("png",)) -> list[FigureJob]:
    """The within-subject and learning-effect figures of every metric of a
    :class:`~sa_cli.study.analysis.StudyResults` (draw them with :func:`render`)."""
    design = results.design
    first = design.within[0]
    names = list(results.metrics)
    fmt = tuple(formats)
    jobs = [FigureJob("within", (results.cells, [(m, units.get(m, "")) for m in names], first, design.subject,
                                 list(levels)), fig_dir, f"{stem}_by_{first}",
                      f"Per {first}: a box of the subject means (n per box below it), each subject's means joined "
                      "by a line.", fmt)]
    blocks = {m: r.blocks for m, r in results.metrics.items() if r.blocks is not None}
    if blocks and design.block:
        jobs.append(FigureJob("blocks", (blocks, dict(units), design.block, first, list(levels)), fig_dir,
                              f"{stem}_by_{design.block}", f"Learning effect: mean ± 95% CI over subjects per "
                              f"{design.block} and {first} (n subjects per point in the legend).", fmt))
    return jobs
