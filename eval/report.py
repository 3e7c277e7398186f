"""``alight report CAMPAIGN_DIR``: a campaign's results as a report a researcher can use.

Reads ``trials.parquet`` (and, for the per-frame shadow bins, each rendered trial's
``metrics.json``) and writes into the campaign folder ``report.html`` (one
self-contained file: the plots embedded as base64 PNG, no script, opens offline),
``report.md`` and the PNGs in ``plots/``:

- success rate against platform speed with Wilson 95% intervals, one curve per detector
  variant (and per motion profile when more than one was flown);
- touchdown offset and relative-velocity distributions, time to land;
- detection rate against the tag's shadow fraction (frames with the tag visible, pooled
  over the rendered trials) and against sun elevation;
- failure modes broken down by every axis; the failing trials with their reason, seed and
  the command that re-flies exactly that trial.

A trial that raised (failure mode ``error``) is listed with its error and left out of
every rate: it says nothing about landing. Rates pool trials (or, for detection, frames)
as independent Bernoulli draws; frames of one flight are correlated, so the detection
intervals are narrower than they should be (said in the report).
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

import numpy as np

from ..runtime import atomic_savefig, atomic_write_text

__all__ = ["wilson_interval", "read_rows", "write_report", "Z95"]

#: The standard normal's 97.5% quantile: a two-sided 95% interval.
Z95 = 1.959963984540054


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (Wilson 1927) for ``k`` successes in ``n`` trials:
    (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n), p = k/n. (nan, nan) for n = 0."""
    if n <= 0:
        return math.nan, math.nan
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # The interval holds p exactly; rounding alone can put 1.0 a hair above centre + half
    # for k = n (or 0.0 below centre - half for k = 0).
    return min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half))


def read_rows(campaign_dir) -> list[dict]:
    """The rows of the campaign in ``campaign_dir`` as ``trials.parquet`` holds them."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(campaign_dir) / "trials.parquet").to_pylist()


# ------------------------------------------------------------------ grouping helpers


def _bins(values: list[float], max_points: int = 8) -> tuple[np.ndarray, list[int]]:
    """(x positions, index per value): the distinct values when there are few, else
    ``max_points`` equal bins over their range (bin centres)."""
    v = np.asarray(values, dtype=float)
    distinct = np.unique(v)
    if len(distinct) <= max_points:
        return distinct, [int(np.searchsorted(distinct, x)) for x in v]
    edges = np.linspace(v.min(), v.max(), max_points + 1)
    idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, max_points - 1)
    return (edges[:-1] + edges[1:]) / 2, [int(i) for i in idx]


def _groups(rows: list[dict]) -> dict[str, list[dict]]:
    """Rows by curve: detector variant, and motion profile when more than one was flown."""
    profiles = {r["motion_profile"] for r in rows}
    out: dict[str, list[dict]] = {}
    for r in rows:
        name = r["detector_variant"] + (f", {r['motion_profile']}" if len(profiles) > 1 else "")
        out.setdefault(name, []).append(r)
    return dict(sorted(out.items()))


def _rate_curve(rows: list[dict], x_key: str, ok) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Binned (x, [(k, n), ...]) of ``ok(row)`` over the rows' ``x_key``."""
    xs, idx = _bins([r[x_key] for r in rows])
    kn = [[0, 0] for _ in xs]
    for r, i in zip(rows, idx):
        kn[i][0] += bool(ok(r))
        kn[i][1] += 1
    return xs, [tuple(c) for c in kn]


def _errorbars(ax, x, kn, label: str, marker: str = "o-") -> None:
    pts = [(xi, k / n, *wilson_interval(k, n)) for xi, (k, n) in zip(x, kn) if n > 0]
    if not pts:
        return
    a = np.array(pts)
    ax.errorbar(a[:, 0], a[:, 1], yerr=[a[:, 1] - a[:, 2], a[:, 3] - a[:, 1]], fmt=marker, capsize=3, label=label)


# ------------------------------------------------------------------ figures


def _fig_success_vs_speed(rows):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4.5))
    ax = fig.add_subplot()
    for name, rs in _groups(rows).items():
        x, kn = _rate_curve(rs, "platform_speed_mps", lambda r: r["landed"])
        _errorbars(ax, x, kn, f"{name} (n={len(rs)})")
    ax.set(xlabel="platform speed [m/s]", ylabel="success rate", ylim=(-0.03, 1.03),
           title="Landing success against platform speed (Wilson 95% intervals)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _hist(ax, groups, key: str, xlabel: str) -> None:
    vals = [r[key] for rs in groups.values() for r in rs if r[key] is not None]
    if not vals:
        ax.text(0.5, 0.5, "no touchdowns", ha="center", transform=ax.transAxes)
        return
    edges = np.histogram_bin_edges(vals, bins=min(20, max(5, len(vals) // 3)))
    for name, rs in groups.items():
        v = [r[key] for r in rs if r[key] is not None]
        if v:
            ax.hist(v, bins=edges, histtype="step", linewidth=1.5, label=f"{name} ({len(v)})")
    ax.set(xlabel=xlabel, ylabel="trials")
    ax.legend(fontsize=7)


def _fig_touchdown(rows):
    from matplotlib.figure import Figure

    groups = _groups(rows)
    fig = Figure(figsize=(11, 3.6))
    axs = fig.subplots(1, 3)
    for ax, (key, label) in zip(axs, (("touchdown_offset_m", "touchdown offset from the tag [m]"),
                                      ("descent_speed_mps", "relative descent speed [m/s]"),
                                      ("horizontal_speed_mps", "relative horizontal speed [m/s]"))):
        _hist(ax, groups, key, label)
    fig.suptitle("At touchdown (every contact, landed or not)", fontsize=10)
    return fig


def _fig_time_to_land(rows):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    for name, rs in _groups(rows).items():
        pts = [(r["platform_speed_mps"], r["time_to_land_s"]) for r in rs if r["landed"]]
        if pts:
            a = np.array(pts)
            ax.plot(a[:, 0], a[:, 1], "o", alpha=0.7, label=f"{name} ({len(pts)} landed)")
    ax.set(xlabel="platform speed [m/s]", ylabel="time to land [s]", title="Time to land (landed trials)")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    return fig


def _shadow_bins(out: Path, rows) -> dict[str, tuple[list[str], np.ndarray, np.ndarray]]:
    """Per variant: (bin labels, visible frames, detected frames) pooled over the
    rendered trials' ``metrics.json`` ``tag_view``."""
    acc: dict = {}
    for r in rows:
        if r["camera_mode"] != "rendered" or r["tag_visible_frames"] is None:
            continue
        try:
            tv = json.loads((out / "trials" / r["key"] / "metrics.json").read_text())["tag_view"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        labels, vis, det = acc.get(r["detector_variant"], (tv["shadow_bins"], 0, 0))
        acc[r["detector_variant"]] = (labels, vis + np.array(tv["bin_visible"]), det + np.array(tv["bin_detected"]))
    return dict(sorted(acc.items()))


def _fig_detection(out: Path, rows):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4))
    ax1, ax2 = fig.subplots(1, 2)
    for name, (labels, vis, det) in _shadow_bins(out, rows).items():
        _errorbars(ax1, np.arange(len(labels)), list(zip(det.tolist(), vis.tolist())), name)
        ax1.set_xticks(range(len(labels)), labels, fontsize=8)
    ax1.set(xlabel="shadow fraction of the tag (scene geometry)", ylabel="detection rate (tag visible)",
            ylim=(-0.03, 1.03), title="Detection against shadow (frames pooled)")
    rendered = [r for r in rows if r["camera_mode"] == "rendered" and r["tag_visible_frames"]]
    by_variant: dict[str, list] = {}
    for r in rendered:
        by_variant.setdefault(r["detector_variant"], []).append(r)
    for name, rs in sorted(by_variant.items()):
        xs, idx = _bins([r["sun_elevation_deg"] for r in rs])
        kn = [[0, 0] for _ in xs]
        for r, i in zip(rs, idx):
            kn[i][0] += round(r["detection_rate_visible"] * r["tag_visible_frames"])
            kn[i][1] += r["tag_visible_frames"]
        _errorbars(ax2, xs, [tuple(c) for c in kn], name)
    ax2.set(xlabel="sun elevation [deg]", ylabel="detection rate (tag visible)", ylim=(-0.03, 1.03),
            title="Detection against sun elevation (frames pooled)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "no rendered trial with the tag in view", ha="center", transform=ax.transAxes)
    return fig


def _axis_columns(out: Path, rows) -> list[str]:
    """The design's axis columns (from design.json), plus 'part' when there are parts."""
    try:
        design = json.loads((out / "design.json").read_text())["trials"]
        cols = list(dict.fromkeys(k for t in design for k in t["values"]))
    except (OSError, ValueError, KeyError):
        cols = []
    if len({r["part"] for r in rows}) > 1:
        cols.insert(0, "part")
    return [c for c in cols if c in rows[0]]


def _axis_labels(rows, col: str) -> tuple[list[str], list[int]]:
    """Category labels of an axis column and each row's index: numbers binned; a row
    without the axis (another part's) is 'n/a'."""
    vals = [r[col] for r in rows]
    nums = [v for v in vals if v is not None]
    if nums and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in nums):
        xs, idx = _bins(nums, 6)
        half = (xs[1] - xs[0]) / 2 if len(xs) > 1 and len(np.unique(nums)) > 6 else 0.0
        labels = [f"{x - half:.3g}-{x + half:.3g}" if half else f"{x:.4g}" for x in xs]
        it = iter(idx)
        out = [len(labels) if v is None else next(it) for v in vals]
        return labels + (["n/a"] if len(nums) < len(vals) else []), out
    labels = sorted({"n/a" if v is None else str(v) for v in vals})
    return labels, [labels.index("n/a" if v is None else str(v)) for v in vals]


def _failure_table(rows, col: str) -> tuple[list[str], list[str], np.ndarray]:
    """(axis labels, failure modes, counts (modes, labels))."""
    labels, idx = _axis_labels(rows, col)
    modes = sorted({r["failure_mode"] for r in rows}, key=lambda m: (m != "landed", m))
    counts = np.zeros((len(modes), len(labels)), dtype=int)
    for r, i in zip(rows, idx):
        counts[modes.index(r["failure_mode"]), i] += 1
    return labels, modes, counts


def _fig_failures(rows, cols: list[str]):
    from matplotlib.figure import Figure

    cols = cols or ["variant"]
    fig = Figure(figsize=(8, 2.8 * len(cols) + 0.6))
    axs = np.atleast_1d(fig.subplots(len(cols), 1))
    for ax, col in zip(axs, cols):
        labels, modes, counts = _failure_table(rows, col)
        bottom = np.zeros(len(labels))
        for m, c in zip(modes, counts):
            ax.bar(range(len(labels)), c, bottom=bottom, label=m)
            bottom += c
        ax.set_xticks(range(len(labels)), labels, fontsize=8, rotation=20)
        ax.set(ylabel="trials", title=f"outcomes by {col}")
        ax.legend(fontsize=7, ncols=3)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ text


def _refly(out: Path, r: dict) -> str:
    return f"alight land --config {out}/trials/{r['key']}/config.toml --seed {r['seed']} --out runs/{r['key']}"


def _summary_rows(rows) -> list[list[str]]:
    """[group, trials, landed, rate, Wilson 95%] for all trials and per curve."""
    flown = [r for r in rows if r["failure_mode"] not in ("error", "lost-worker")]
    out = []
    for name, rs in [("all", flown), *_groups(flown).items()]:
        k, n = sum(r["landed"] for r in rs), len(rs)
        lo, hi = wilson_interval(k, n)
        out.append([name, str(n), str(k), f"{100 * k / n:.1f}%" if n else "-", f"{100 * lo:.1f}-{100 * hi:.1f}%"
                    if n else "-"])
    return out


def _failing(out: Path, rows, axes: list[str]) -> tuple[list[str], list[list[str]]]:
    head = ["trial", "key", *[a for a in axes if a != "part"], "seed", "failure", "reason", "re-fly"]
    body = [[str(r["trial"]), r["key"], *[_fmt(r[a]) for a in axes if a != "part"], str(r["seed"]),
             r["failure_mode"], r["reason"], _refly(out, r)] for r in rows if not r["landed"]]
    return head, body


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def _md_table(head: list[str], body: list[list[str]]) -> str:
    esc = [[c.replace("|", "\\|") for c in row] for row in [head, *body]]
    lines = ["| " + " | ".join(esc[0]) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in esc[1:]])


def _html_table(head: list[str], body: list[list[str]]) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    b = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in body)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"


_CSS = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:12px;margin:1em 0}td,th{border:1px solid #ccc;padding:3px 6px;"
        "text-align:left;vertical-align:top}th{background:#f0f0f0}img{max-width:100%;display:block;margin:1em 0}"
        "code,td:last-child{font-family:monospace;font-size:11px}")


def _sections(out: Path, rows, campaign: dict) -> list[tuple[str, str, list]]:
    """(heading, text, [tables as (head, body)]) of the report, before the plots' own."""
    axes = _axis_columns(out, rows)
    errors = [r for r in rows if r["failure_mode"] in ("error", "lost-worker")]
    code = f"alight {rows[0]['alight_version']}, sources {rows[0]['source_sha256']}"
    n_geo = sum(r["camera_mode"] == "geometric" for r in rows)
    intro = (f"{len(rows)} trials ({n_geo} with the geometric camera: projected corners, NOT rendered), {code}. "
             f"Trials that raised ({len(errors)}) are left out of every rate. Detection rates pool frames, which are "
             f"correlated within a flight: their intervals are too narrow.")
    sections = [(f"Campaign {campaign.get('campaign', out.name)}", intro,
                 [(["group", "trials", "landed", "rate", "Wilson 95%"], _summary_rows(rows))])]
    fail_tables = []
    for col in axes:
        labels, modes, counts = _failure_table(rows, col)
        fail_tables.append(([col, *modes], [[lab, *[str(c) for c in counts[:, j]]] for j, lab in enumerate(labels)]))
    sections.append(("Outcomes by axis", "Failure modes (touchdown reasons, timeouts, errors) per axis value.",
                     fail_tables))
    sections.append(("Failing trials", "Each command re-flies exactly that trial (its config and seed).",
                     [_failing(out, rows, axes)]))
    if errors:
        sections.append(("Errors", "Trials that raised; the traceback is in trials/<key>/error.json.",
                         [(["trial", "key", "seed", "error"], [[str(r["trial"]), r["key"], str(r["seed"]),
                                                                r["error"] or ""] for r in errors])]))
    return sections


def _figures(out: Path, rows) -> list[tuple[str, str, object]]:
    flown = [r for r in rows if r["failure_mode"] not in ("error", "lost-worker")] or rows
    return [("success_vs_speed", "Success rate against platform speed", _fig_success_vs_speed(flown)),
            ("touchdown", "Touchdown offset and relative velocity", _fig_touchdown(flown)),
            ("time_to_land", "Time to land", _fig_time_to_land(flown)),
            ("detection", "Detection against shadow fraction and sun elevation", _fig_detection(out, flown)),
            ("failures_by_axis", "Outcomes by axis", _fig_failures(rows, _axis_columns(out, rows)))]


def write_report(campaign_dir) -> dict:
    """Write report.html, report.md and plots/*.png into ``campaign_dir``; return their paths."""
    out = Path(campaign_dir)
    rows = read_rows(out)
    if not rows:
        raise ValueError(f"{out}: the campaign has no finished trial yet")
    try:
        campaign = json.loads((out / "campaign.json").read_text())
    except (OSError, ValueError):
        campaign = {}
    pngs = []
    for name, title, fig in _figures(out, rows):
        path = out / "plots" / f"{name}.png"
        atomic_savefig(fig, path, dpi=100, bbox_inches="tight")
        pngs.append((title, path))
    sections = _sections(out, rows, campaign)
    md, body = [], []
    for head, text, tables in sections:
        md += [f"## {head}", "", text, ""] + [_md_table(*t) + "\n" for t in tables]
        body += [f"<h2>{html.escape(head)}</h2><p>{html.escape(text)}</p>"] + [_html_table(*t) for t in tables]
        if head.startswith("Campaign"):   # the plots right after the summary
            for title, path in pngs:
                data = base64.b64encode(path.read_bytes()).decode("ascii")
                md += [f"### {title}", "", f"![{title}](plots/{path.name})", ""]
                body.append(f"<h3>{html.escape(title)}</h3><img alt=\"{html.escape(title)}\" "
                            f"src=\"data:image/png;base64,{data}\">")
    md[0] = "# " + md[0][3:]
    body[0] = body[0].replace("<h2>", "<h1>", 1).replace("</h2>", "</h1>", 1)
    atomic_write_text(out / "report.md", "\n".join(md) + "\n")
    title = html.escape(sections[0][0])
    atomic_write_text(out / "report.html", f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{title}</title>"
                                           f"<style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n")
    return {"html": out / "report.html", "md": out / "report.md", "plots": [p for _, p in pngs]}
