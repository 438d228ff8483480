"""Reports: the Trace, and what is made from it and the verdicts — never recomputing physics.

- :mod:`reports.trace`: the Trace (per-control-step rows + meta), atomic .npz save/load.
- :mod:`reports.verdicts`, :mod:`reports.bundle`: verdicts.json and the results bundle (results.json):
  dataclasses, loaders, validators whose errors name the field, the value and what was expected.
- :mod:`reports.html`: :func:`~reports.html.render_report` — the self-contained report.html.
- :mod:`reports.mcap_writer`: :func:`~reports.mcap_writer.write_mcap` — a Foxglove-ready MCAP per run.
- :mod:`reports.render`: :func:`~reports.render.render_from_dir` — re-render from saved results.
- :mod:`reports.foxglove_layout`: the shipped Foxglove layout (layouts/jetcub.json).

Importing this package imports nothing heavy: plotly and foxglove load only when rendering.
"""
