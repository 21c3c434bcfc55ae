"""How a Run, a Study and a Diagram show themselves in Jupyter: HTML tables and small SVG plots,
made here without a plotting library (a recording of a million rows is drawn as the minimum and
maximum of each pixel column)."""

from __future__ import annotations

import html
import math
from typing import Optional, Sequence

import numpy as np

_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"]
_WIDTH, _HEIGHT, _PAD = 420, 170, 30


def _num(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(v)
    if isinstance(v, (float, np.floating)):
        return "-" if not math.isfinite(v) else f"{v:.4g}"
    return html.escape(str(v)) if v is not None else "-"


def table(headers: Sequence[str], rows: Sequence[Sequence]) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{_num(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _envelope(x: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """At most 2 x `columns` points: per pixel column its first x with the minimum of y and its
    last x with the maximum."""
    n = len(x)
    if n <= 2 * columns:
        return x, y
    edges = (np.arange(columns + 1) * n) // columns
    xs, ys = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = y[a:b]
        xs += [x[a], x[b - 1]]
        ys += [np.nanmin(seg), np.nanmax(seg)]
    return np.asarray(xs), np.asarray(ys)


def svg_lines(x: np.ndarray, series: Sequence[tuple[str, np.ndarray]], xlabel: str,
              dashed: Sequence[bool] = ()) -> str:
    """A small line plot of each (label, y) against x, with its legend."""
    x = np.asarray(x, dtype=float)
    lines = [(label, *_envelope(x, np.asarray(y, dtype=float), _WIDTH)) for label, y in series]
    finite = [v for _, _, ys in lines for v in ys if math.isfinite(v)]
    if len(x) == 0 or not finite:
        return ""
    x0, x1 = float(np.nanmin(x)), float(np.nanmax(x))
    y0, y1 = min(finite), max(finite)
    if x1 == x0:
        x1 = x0 + 1
    if y1 == y0:
        y0, y1 = y0 - 1, y1 + 1
    w, h = _WIDTH - 2 * _PAD, _HEIGHT - 2 * _PAD

    def px(v: float) -> float:
        return _PAD + (v - x0) / (x1 - x0) * w

    def py(v: float) -> float:
        return _PAD + (1 - (v - y0) / (y1 - y0)) * h

    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{_WIDTH}" height="{_HEIGHT + 14 * len(lines)}" '
             f'font-family="sans-serif" font-size="10">',
             f'<rect x="{_PAD}" y="{_PAD}" width="{w}" height="{h}" fill="none" stroke="#999"/>',
             f'<text x="{_PAD}" y="{_PAD - 6}">{_num(y1)}</text>',
             f'<text x="{_PAD}" y="{_PAD + h + 12}">{_num(y0)}</text>',
             f'<text x="{_PAD + w}" y="{_PAD + h + 12}" text-anchor="end">{html.escape(xlabel)} '
             f'{_num(x0)} .. {_num(x1)}</text>']
    for k, (label, xs, ys) in enumerate(lines):
        color = _COLORS[k % len(_COLORS)]
        dash = ' stroke-dasharray="4 3"' if k < len(dashed) and dashed[k] else ""
        runs, cur = [], []
        for a, b in zip(xs, ys):
            if math.isfinite(b):
                cur.append(f"{px(a):.1f},{py(b):.1f}")
            elif cur:
                runs.append(cur)
                cur = []
        if cur:
            runs.append(cur)
        for r in runs:
            parts.append(f'<polyline fill="none" stroke="{color}" stroke-width="1.2"{dash} '
                         f'points="{" ".join(r)}"/>')
        ly = _HEIGHT + 14 * k + 4
        parts.append(f'<line x1="{_PAD}" x2="{_PAD + 16}" y1="{ly}" y2="{ly}" stroke="{color}"{dash}/>'
                     f'<text x="{_PAD + 20}" y="{ly + 3}">{html.escape(label)}</text>')
    parts.append("</svg>")
    return "".join(parts)


def metrics_tables(metrics: dict) -> str:
    out = []
    for block, report in metrics.items():
        if not isinstance(report, dict) or report.get("type") != "metrics":
            continue
        rows = [[e.get("estimate"), e.get("reference"), e.get("max_abs_error"), e.get("rmse"),
                 e.get("bias"), e.get("lag")] for e in report.get("elements", [])]
        out.append(f"<p>metrics <b>{html.escape(block)}</b></p>" +
                   table(["estimate", "reference", "max|error|", "rmse", "bias", "lag"], rows))
    return "".join(out)


def run_html(run) -> str:
    head = (f"<p><b>blockflow run</b>: {html.escape(run.status)}, {run.steps} steps of "
            f"{html.escape(run.solver)} to t = {run.t_final:g} in {run.seconds:.3g} s</p>")
    plot = ""
    for name in run.sinks:
        try:
            rec = run.sinks[name]
        except Exception:  # a file that cannot be read shows as nothing here
            continue
        fields = [f for f in rec.dtype.names or () if f != "t"][:4]
        if fields and len(rec):
            plot = f"<p>sink <b>{html.escape(name)}</b></p>" + svg_lines(
                rec["t"], [(f, rec[f]) for f in fields], "t")
            break
    return head + metrics_tables(run.metrics) + plot


def _mean_columns(summary: np.ndarray) -> list[str]:
    return [n for n in summary.dtype.names or () if n.endswith(".mean")]


def study_html(study) -> str:
    head = (f"<p><b>blockflow study</b>: {html.escape(study.status)}, {study.done} runs, "
            f"{study.failed} failed, in {study.seconds:.3g} s</p>")
    s = study.summary
    if not len(s):
        return head
    means = _mean_columns(s)
    keys = [n for n in s.dtype.names if "." in n and not n.startswith("metrics.")
            and n.split(".")[-1] not in ("mean", "std", "ci95_low", "ci95_high")]
    rows, headers = [], keys + ["n"] + [m[:-5] + " (95% interval)" for m in means[:3]]
    for r in s[:30]:
        rows.append([r[k] for k in keys] + [r["n"]] +
                    [f"{_num(r[m])} [{_num(r[m[:-5] + '.ci95_low'])}, "
                     f"{_num(r[m[:-5] + '.ci95_high'])}]" for m in means[:3]])
    plot = ""
    numeric = [k for k in keys if np.issubdtype(s[k].dtype, np.number)]
    if means and numeric:
        # The first metric's means with their 95% intervals (dashed) against the first numeric
        # key, a line per value of the second.
        x, base = numeric[0], means[0][:-5]
        xs = np.unique(s[x])
        other = next((k for k in numeric if k != x), None)
        series, dashed = [], []
        for g in (np.unique(s[other])[:6] if other else [None]):
            sel = s if g is None else s[s[other] == g]
            at = np.searchsorted(xs, sel[x])
            label = base if g is None else f"{other} = {g:g}"
            for suffix, name in ((".mean", label), (".ci95_low", "95% low"),
                                 (".ci95_high", "95% high")):
                full = np.full(len(xs), np.nan)
                full[at] = sel[base + suffix]
                series.append((name, full))
                dashed.append(suffix != ".mean")
        plot = svg_lines(xs, series, x, dashed)
    more = f"<p>{len(s) - 30} more rows in summary</p>" if len(s) > 30 else ""
    return head + table(headers, rows) + more + plot


def diagram_svg(dot_text: str, dot_program: Optional[str]) -> Optional[str]:
    """The DOT text drawn by Graphviz's ``dot -Tsvg``; None without Graphviz."""
    if not dot_program:
        return None
    import subprocess

    r = subprocess.run([dot_program, "-Tsvg"], input=dot_text.encode(), capture_output=True,
                       check=False)
    return r.stdout.decode() if r.returncode == 0 else None
