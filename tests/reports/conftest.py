"""Session fixtures for the report tests: real closed-loop runs (see report_inputs.py)."""

from __future__ import annotations

import pytest
from report_inputs import EXPLORATION, FMU_VALIDATION, STABLE_RANGE, fly, make_verdicts, with_lemma1_inputs

from reports.trace import Trace


@pytest.fixture(scope="session")
def task1_run():
    return fly("task1", 1.0)


@pytest.fixture(scope="session")
def task1_trace(task1_run) -> Trace:
    return task1_run[0]


@pytest.fixture(scope="session")
def task1_full(task1_run) -> Trace:
    """Task 1 with every row the MCAP evidence needs."""
    return with_lemma1_inputs(*task1_run)


@pytest.fixture(scope="session")
def hover_momentum_trace() -> Trace:
    return fly("hover", 1.0, kind="momentum-based")[0]


@pytest.fixture(scope="session")
def fig2_runs() -> dict:
    """Fig. 2 input from real chirp runs: two per controller, 1 s each."""
    from controller.references import chirp_frequency

    out: dict[str, list] = {"task-based": [], "momentum-based": []}
    for kind, gains in (("task-based", dict(c0=40.0, c1=60.0)), ("task-based", dict(c0=70.0, c1=35.0)),
                        ("momentum-based", dict(c2=30.0)), ("momentum-based", dict(c2=55.0))):
        tr, _ = fly("chirp", 1.0, kind=kind, **gains)
        out[kind].append({"label": f"{kind} {gains}", "gains": gains, "t": tr["t"].tolist(),
                          "frequency_hz": chirp_frequency(tr["t"]).tolist(),
                          "rot_error_norm": tr["rot_error"].tolist()})
    return {"runs": out, "note": "test input: 1 s of the chirp"}


@pytest.fixture(scope="session")
def results_dir(tmp_path_factory, task1_full, hover_momentum_trace, fig2_runs):
    """A saved results folder as `jetcub verify` would leave it: verdicts.json, results.json, traces."""
    import json

    d = tmp_path_factory.mktemp("results")
    task1_full.save(d / "task1.npz")
    hover_momentum_trace.save(d / "hover-momentum.npz")
    (d / "verdicts.json").write_text(json.dumps(make_verdicts(task1_full, hover_momentum_trace)))
    results = {"schema": "jetcub-results/1", "verdicts": "verdicts.json",
               "traces": {"task1": "task1.npz", "hover-momentum": "hover-momentum.npz"},
               "mcap": {"task1": "task1.mcap"}, "fig2": fig2_runs, "stable_range": STABLE_RANGE,
               "exploration": EXPLORATION, "fmu_validation": FMU_VALIDATION}
    (d / "results.json").write_text(json.dumps(results))
    return d
