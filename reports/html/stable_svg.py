"""The STABLE-RANGE gain maps as static SVG (no plotly: they must render anywhere)."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..bundle_sections import StableGrid1D, StableGrid2D, StableRange
from .common import _caption, _esc, _fmt_num

# --------------------------------------------------------------------------------------------
# STABLE-RANGE: static SVG
# --------------------------------------------------------------------------------------------

_SEQ = ((0.267, 0.005, 0.329), (0.229, 0.322, 0.546), (0.128, 0.567, 0.551), (0.369, 0.789, 0.383),
        (0.993, 0.906, 0.144))  # viridis stops


def _seq_color(u: float) -> str:
    u = min(1.0, max(0.0, u)) * (len(_SEQ) - 1)
    i = min(int(u), len(_SEQ) - 2)
    a, b, w = _SEQ[i], _SEQ[i + 1], u - i
    return "#" + "".join(f"{int(round(255 * (x + (y - x) * w))):02x}" for x, y in zip(a, b))


def _value_to_pos(values: np.ndarray, v: float, x0: float, cell: float) -> float:
    """Pixel of gain value ``v`` on an axis whose cell i (width ``cell``) is centred on values[i]."""
    idx = np.arange(values.size, dtype=float)
    if values.size == 1:
        pos = 0.0 if v == values[0] else (-0.5 if v < values[0] else 0.5)
    elif v < values[0]:
        pos = (v - values[0]) / (values[1] - values[0])
    elif v > values[-1]:
        pos = values.size - 1 + (v - values[-1]) / (values[-1] - values[-2])
    else:
        pos = float(np.interp(v, values, idx))
    pos = min(max(pos, -0.5), values.size - 0.5)
    return x0 + (pos + 0.5) * cell


def _cell_fill(stable: bool, m: float, lo: float, hi: float) -> str:
    if not stable:
        return "#c0392b"
    if not math.isfinite(m) or not math.isfinite(lo):
        return "#4caf50"
    return _seq_color(0.5 if hi <= lo else (m - lo) / (hi - lo))


def _legend_svg(x: float, y: float, lo: float, hi: float, label: str, has_margin: bool, gid: str) -> str:
    parts = [f'<rect x="{x}" y="{y}" width="14" height="14" fill="#c0392b"/>'
             f'<text x="{x + 20}" y="{y + 11}">unstable (×)</text>']
    if has_margin:
        stops = "".join(f'<stop offset="{i / 4:.2f}" stop-color="{_seq_color(i / 4)}"/>' for i in range(5))
        parts.append(f'<defs><linearGradient id="{gid}">{stops}</linearGradient></defs>'
                     f'<rect x="{x + 120}" y="{y}" width="120" height="14" fill="url(#{gid})"/>'
                     f'<text x="{x + 120}" y="{y + 28}">{_esc(_fmt_num(lo))}</text>'
                     f'<text x="{x + 240}" y="{y + 28}" text-anchor="end">{_esc(_fmt_num(hi))}</text>'
                     f'<text x="{x + 250}" y="{y + 11}">stable: {_esc(label or "margin")}</text>')
    else:
        parts.append(f'<rect x="{x + 120}" y="{y}" width="14" height="14" fill="#4caf50"/>'
                     f'<text x="{x + 140}" y="{y + 11}">stable</text>')
    parts.append(f'<rect x="{x}" y="{y + 36}" width="22" height="12" fill="none" stroke="#000" stroke-width="2.5" '
                 f'stroke-dasharray="6 3"/><text x="{x + 28}" y="{y + 46}">'
                 "the paper's stable range (Sec. IV B)</text>")
    return "".join(parts)


def svg_stable_map_2d(g: StableGrid2D, paper: Mapping[str, tuple[float, float]]) -> str:
    """Heat map of the task-based scan: c0 along x, c1 along y, the paper's rectangle outlined."""
    cell = max(14.0, min(44.0, 520.0 / max(g.c0.size, g.c1.size)))
    x0, y0 = 70.0, 20.0
    W, H = g.c0.size * cell, g.c1.size * cell
    margin = g.margin if g.margin is not None else np.full(g.stable.shape, np.nan)
    ok = g.stable & np.isfinite(margin)
    lo, hi = (float(margin[ok].min()), float(margin[ok].max())) if ok.any() else (math.nan, math.nan)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" class="heat" width="{max(x0 + W + 20, 640):.0f}" '
             f'height="{y0 + H + 130:.0f}" font-size="11" font-family="system-ui, sans-serif">']
    for i, c0 in enumerate(g.c0):
        for j, c1 in enumerate(g.c1):
            x, y = x0 + i * cell, y0 + (g.c1.size - 1 - j) * cell
            st, m = bool(g.stable[i, j]), float(margin[i, j])
            tip = f"c0 = {_fmt_num(float(c0))}, c1 = {_fmt_num(float(c1))}: {'stable' if st else 'UNSTABLE'}"
            if math.isfinite(m):
                tip += f", {g.margin_label or 'margin'} = {_fmt_num(m)}"
            parts.append(f'<rect x="{x:.1f}" y="{y:.1f}" width="{cell:.1f}" height="{cell:.1f}" '
                         f'fill="{_cell_fill(st, m, lo, hi)}" stroke="#fff" stroke-width="1">'
                         f"<title>{_esc(tip)}</title></rect>")
            if not st:
                parts.append(f'<text x="{x + cell / 2:.1f}" y="{y + cell / 2 + 4:.1f}" text-anchor="middle" '
                             f'fill="#fff" font-size="{min(16, cell * 0.6):.0f}">×</text>')
    step0, step1 = max(1, g.c0.size // 12), max(1, g.c1.size // 12)
    for i in range(0, g.c0.size, step0):
        parts.append(f'<text x="{x0 + (i + 0.5) * cell:.1f}" y="{y0 + H + 14:.1f}" text-anchor="middle">'
                     f'{_esc(_fmt_num(float(g.c0[i])))}</text>')
    for j in range(0, g.c1.size, step1):
        parts.append(f'<text x="{x0 - 6:.1f}" y="{y0 + (g.c1.size - 1 - j + 0.5) * cell + 4:.1f}" text-anchor="end">'
                     f'{_esc(_fmt_num(float(g.c1[j])))}</text>')
    parts.append(f'<text x="{x0 + W / 2:.1f}" y="{y0 + H + 32:.1f}" text-anchor="middle" font-size="13">c0</text>'
                 f'<text x="16" y="{y0 + H / 2:.1f}" text-anchor="middle" font-size="13" '
                 f'transform="rotate(-90 16 {y0 + H / 2:.1f})">c1</text>')
    if "c0" in paper and "c1" in paper:
        (a0, b0), (a1, b1) = paper["c0"], paper["c1"]
        xa, xb = _value_to_pos(g.c0, a0, x0, cell), _value_to_pos(g.c0, b0, x0, cell)
        # y grows downwards: c1 = b1 is the top edge
        yb = y0 + H - (_value_to_pos(g.c1, b1, 0.0, cell))
        ya = y0 + H - (_value_to_pos(g.c1, a1, 0.0, cell))
        parts.append(f'<rect class="paper-range" x="{xa:.1f}" y="{yb:.1f}" '
                     f'width="{xb - xa:.1f}" height="{ya - yb:.1f}" '
                     f'fill="none" stroke="#000" stroke-width="2.5" stroke-dasharray="6 3">'
                     f'<title>paper: {a0} &lt; c0 &lt; {b0}, {a1} &lt; c1 &lt; {b1}</title></rect>')
    parts.append(f'<g transform="translate(0 {y0 + H + 48:.0f})">'
                 + _legend_svg(x0, 0, lo, hi, g.margin_label, ok.any(), "jc-grad-2d") + "</g></svg>")
    return "".join(parts)


def svg_stable_map_1d(g: StableGrid1D, paper: Mapping[str, tuple[float, float]]) -> str:
    """Strip of the momentum-based scan over c2, the paper's interval outlined."""
    cell = max(14.0, min(44.0, 640.0 / g.c2.size))
    x0, y0, h = 70.0, 20.0, 34.0
    W = g.c2.size * cell
    margin = g.margin if g.margin is not None else np.full(g.stable.shape, np.nan)
    ok = g.stable & np.isfinite(margin)
    lo, hi = (float(margin[ok].min()), float(margin[ok].max())) if ok.any() else (math.nan, math.nan)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" class="heat" width="{max(x0 + W + 20, 640):.0f}" '
             f'height="{y0 + h + 130:.0f}" font-size="11" font-family="system-ui, sans-serif">']
    for i, c2 in enumerate(g.c2):
        x = x0 + i * cell
        st, m = bool(g.stable[i]), float(margin[i])
        tip = f"c2 = {_fmt_num(float(c2))}: {'stable' if st else 'UNSTABLE'}"
        if math.isfinite(m):
            tip += f", {g.margin_label or 'margin'} = {_fmt_num(m)}"
        parts.append(f'<rect x="{x:.1f}" y="{y0}" width="{cell:.1f}" height="{h}" fill="{_cell_fill(st, m, lo, hi)}" '
                     f'stroke="#fff" stroke-width="1"><title>{_esc(tip)}</title></rect>')
        if not st:
            parts.append(f'<text x="{x + cell / 2:.1f}" y="{y0 + h / 2 + 5:.1f}" text-anchor="middle" fill="#fff" '
                         f'font-size="14">×</text>')
    step = max(1, g.c2.size // 14)
    for i in range(0, g.c2.size, step):
        parts.append(f'<text x="{x0 + (i + 0.5) * cell:.1f}" y="{y0 + h + 14:.1f}" text-anchor="middle">'
                     f'{_esc(_fmt_num(float(g.c2[i])))}</text>')
    parts.append(f'<text x="{x0 + W / 2:.1f}" y="{y0 + h + 32:.1f}" text-anchor="middle" font-size="13">c2</text>')
    if "c2" in paper:
        a, b = paper["c2"]
        xa, xb = _value_to_pos(g.c2, a, x0, cell), _value_to_pos(g.c2, b, x0, cell)
        parts.append(f'<rect class="paper-range" x="{xa:.1f}" y="{y0 - 4}" width="{xb - xa:.1f}" height="{h + 8}" '
                     f'fill="none" stroke="#000" stroke-width="2.5" stroke-dasharray="6 3">'
                     f'<title>paper: {a} &lt; c2 &lt; {b}</title></rect>')
    parts.append(f'<g transform="translate(0 {y0 + h + 48:.0f})">'
                 + _legend_svg(x0, 0, lo, hi, g.margin_label, ok.any(), "jc-grad-1d") + "</g></svg>")
    return "".join(parts)


def _inside(values: np.ndarray, rng: tuple[float, float]) -> np.ndarray:
    return (values > rng[0]) & (values < rng[1])


def _stable_section(s: StableRange) -> str:
    out = []
    if s.task_based is not None:
        g = s.task_based
        txt = ""
        if "c0" in s.paper and "c1" in s.paper:
            inside = np.outer(_inside(g.c0, s.paper["c0"]), _inside(g.c1, s.paper["c1"]))
            txt = (f" Grid points strictly inside the paper's range: {int(inside.sum())}, of which unstable: "
                   f"{int((inside & ~g.stable).sum())}.")
        out.append(f'<figure id="fig-stable-task"><figcaption>Task-based controller: c0 × c1 '
                   f'({g.c0.size} × {g.c1.size} grid), {int(g.stable.sum())} of {g.stable.size} stable.{txt}'
                   f'</figcaption>{svg_stable_map_2d(g, s.paper)}</figure>')
    if s.momentum_based is not None:
        g1 = s.momentum_based
        txt = ""
        if "c2" in s.paper:
            inside = _inside(g1.c2, s.paper["c2"])
            txt = (f" Grid points strictly inside the paper's range: {int(inside.sum())}, of which unstable: "
                   f"{int((inside & ~g1.stable).sum())}.")
        out.append(f'<figure id="fig-stable-momentum"><figcaption>Momentum-based controller: c2 ({g1.c2.size} '
                   f'values), {int(g1.stable.sum())} stable.{txt}</figcaption>'
                   f'{svg_stable_map_1d(g1, s.paper)}</figure>')
    ranges = ", ".join(f"{lo:g} &lt; {k} &lt; {hi:g}" for k, (lo, hi) in s.paper.items())
    return "".join(out) + _caption(f"Bundle <code>stable_range</code>. Outlined: the paper's ranges ({ranges}). "
                                   "Hover a cell for its gains and margin.")
