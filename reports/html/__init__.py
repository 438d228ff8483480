"""The self-contained HTML compliance report: :func:`render_report`.

One file, ``out_dir/report.html``, viewable with no network: CSS inline, plotly.js inlined once
in the head, every interactive figure a plotly div, the gain maps static SVG. Order: overall
verdict; requirement table (statement, paper source, threshold, measured, verdict, evidence
links); per simulated run the figures of the paper's Figs. 3–7 plus Lemma 1's V and V̇ (steps
where its assumptions fail shaded), σ_min([A B̄]) and the singular values of J̄_ω^s against the
paper's values; Fig. 2 (mean ± variance over the chirp runs); the STABLE-RANGE gain maps with
the paper's ranges outlined; the exploration's worst cases with their reproducing commands;
FMU validation; provenance.

Nothing here recomputes physics: every plotted number is a sample of a Trace row or of the
results bundle (thinned for size: per series, the first and last sample and the minimum and
maximum of each of ``max_points/2`` buckets, so peaks and bound violations survive), or a
display conversion of one (rad → deg, |·|, max over joints, mean and variance over runs).
"""

from .common import MAX_POINTS, fmt_value, thin_indices  # noqa: F401
from .page import build_report_html, render_report  # noqa: F401
from .stable_svg import svg_stable_map_1d, svg_stable_map_2d  # noqa: F401
