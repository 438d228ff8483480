"""The mutant machinery (verification/pipeline/mutants/): the catalog applies, every mutant changes
behaviour, a killed and a surviving mutant are classified as such by a real run of a suite in a
mutated copy, the kill criterion, the isolation of a run (the copy is what is imported; a run
that hangs is killed), and the kill-matrix section of the report. Real subprocesses, real
simulations, no mocks."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from verification.pipeline.mutants import catalog as cat
from verification.pipeline.mutants import probe as pr
from verification.pipeline.mutants import runner

CATALOG = cat.load_catalog()
BY_NAME = {m.name: m for m in CATALOG}
#: mutants whose source may change the generated URDF or the trimmed postures (their probes get a
#: fresh robot cache; the others share the unmodified code's, for speed)
CACHE_SENSITIVE = ("controller/model.py", "controller/frames.py", "verification/robot/")


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory):
    return runner.snapshot_sources(tmp_path_factory.mktemp("snapshot") / "src")


# --- the catalog ---------------------------------------------------------------------------------

def test_catalog_covers_the_required_kinds_of_mistake():
    assert len(CATALOG) >= 20
    assert {m.group for m in CATALOG} == set(cat.GROUPS)
    files = {m.file for m in CATALOG}
    for f in ("controller/laws.py", "controller/model.py", "controller/params.py", "controller/qp.py",
              "controller/references.py", "plant/dart_plant.py", "fmus/controller_fmu.py"):
        assert f in files, f
    assert all(m.models.strip() and m.replacement != m.original for m in CATALOG)


def test_each_original_text_occurs_exactly_once_in_its_file():
    assert cat.check_catalog(CATALOG) == []
    for m in CATALOG:
        assert cat.occurrences(m) == 1, m.name


def test_the_catalog_never_mutates_the_papers_values():
    assert not [m.name for m in CATALOG if m.file == "controller/paper.py"]


def test_bad_catalog_entries_are_named():
    good = {"name": "x-y", "group": "bounds", "file": "controller/qp.py", "original": "eps_abs=self._eps",
            "replacement": "eps_abs=2*self._eps", "models": "m", "probe": "loop:task1:0.1"}

    def toml(*entries):
        return "\n".join("[[mutant]]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in e.items()) for e in entries)

    assert cat.parse_catalog(toml(good))[0].name == "x-y"
    for bad, what in ((dict(good, group="nope"), "group"), (dict(good, replacement=good["original"]), "equals"),
                      (dict(good, probe="run:task9"), "probe"), (dict(good, file="../etc/passwd"), "file"),
                      (dict(good, name="Bad Name"), "name")):
        with pytest.raises(cat.CatalogError, match=what):
            cat.parse_catalog(toml(bad))
    with pytest.raises(cat.CatalogError, match="used twice"):
        cat.parse_catalog(toml(good, good))
    missing = cat.parse_catalog(toml(dict(good, original="text that is nowhere")))
    assert "exactly once" in cat.check_catalog(missing)[0]
    with pytest.raises(cat.CatalogError, match="unknown mutant"):
        cat.select(CATALOG, ["no-such-mutant"])


def test_apply_changes_the_copy_only(snapshot, tmp_path):
    m = BY_NAME["qp-eps-rel-loosened"]
    copy = runner.prepare_copy(snapshot, m, tmp_path / "copy")
    assert m.replacement in (copy / m.file).read_text()
    assert m.original not in (copy / m.file).read_text()
    assert (cat.SOURCE_ROOT / m.file).read_text().count(m.original) == 1  # the working tree is untouched


# --- each mutant changes behaviour ------------------------------------------------------------------

def _probe_in_copy(snapshot, mutant, probes, out, seed_cache=None, cache_dir=None):
    rc = runner.run_in_copy(snapshot, mutant, ["-m", "verification.pipeline.mutants.probe", "--out", str(out), *probes],
                            out.with_suffix(".log"), 600, seed_cache, cache_dir)
    assert rc == 0, out.with_suffix(".log").read_text()[-3000:]
    return pr.load(out)


@pytest.mark.slow
def test_every_mutant_changes_behaviour(snapshot, tmp_path):
    """The unmodified code's probes once; each mutant's own probe in its mutated copy: every one
    differs (no equivalent mutant). A mutant whose probe raised differs too (the error is saved)."""
    probes = sorted({m.probe for m in CATALOG})
    cache = tmp_path / "cache"
    base = _probe_in_copy(snapshot, None, probes, tmp_path / "baseline.npz", cache_dir=cache)
    assert not [k for k in base if k.endswith("/error")], [str(base[k]) for k in base if k.endswith("/error")]

    def one(m):
        seed = None if any(m.file.startswith(s) for s in CACHE_SENSITIVE) else cache
        got = _probe_in_copy(snapshot, m, [m.probe], tmp_path / f"{m.name}.npz", seed)
        return m.name, pr.differences(base, got, m.probe + "/")

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = dict(pool.map(one, CATALOG))
    equivalent = [name for name, diff in results.items() if not diff]
    assert not equivalent, f"mutants whose probe shows no change (equivalent mutants): {equivalent}"


def test_probe_differences_are_exact():
    a = {"p/x": np.array([1.0, np.nan]), "p/e": np.array("boom")}
    assert pr.differences(a, {"p/x": np.array([1.0, np.nan]), "p/e": np.array("boom")}) == []
    assert pr.differences(a, {"p/x": np.array([1.0 + 1e-16 * 2, np.nan]), "p/e": np.array("boom")})
    assert pr.differences(a, {"p/x": np.array([1.0, np.nan])}, "p/") == ["p/e: only in the first"]


# --- the machinery on two cheap mutants ----------------------------------------------------------

def test_a_killed_and_a_surviving_mutant(tmp_path):
    """A blind suite subset (TASK1-COM on 1 s of Task 1): the plant's permuted jet axes are killed
    (the CoM flies off), Task 1's halved amplitude survives it (the CoM error does not see the
    amplitude: the blind spot REFERENCES closes). Run on the executor, each in its own copy."""
    from verification.pipeline.executor import make_executor

    mutants = cat.select(CATALOG, ["plant-jet-axis", "ref-task1-amplitude"])
    suite = runner.subset_suite({"task1": 1.0}, ["TASK1-COM"])
    with make_executor("local", None, 2, timeout=None) as ex:
        doc = runner.run_campaign(mutants, suite, tmp_path / "out", ex)
    paths = runner.write_outputs(doc, tmp_path / "out")
    saved = json.loads(paths["mutants.json"].read_text())
    by = {e["name"]: e for e in saved["mutants"]}
    assert by["plant-jet-axis"]["killed"] and [k["id"] for k in by["plant-jet-axis"]["killed_by"]] == ["TASK1-COM"]
    assert "mm" in by["plant-jet-axis"]["killed_by"][0]["measured"]
    assert not by["ref-task1-amplitude"]["killed"] and by["ref-task1-amplitude"]["statuses"] == {"TASK1-COM": "pass"}
    s = saved["summary"]
    assert s["score"] == 0.5 and s["survived"] == ["ref-task1-amplitude"] and s["kills_nothing"] == []
    assert saved["provenance"]["mutation_score"] == 0.5
    assert all(e["wall_s"] > 0 for e in saved["mutants"])
    # a mutant run keeps its verdicts only; the baseline its outputs
    assert sorted(p.name for p in (tmp_path / "out" / "mutants" / "plant-jet-axis").iterdir()) == \
        ["suite.log", "verdicts.json"]
    assert (tmp_path / "out" / "baseline" / "task1.npz").is_file()


def test_the_kill_criterion():
    base = {"verdicts": {"A": {"status": "pass", "measured": "a", "value": 1.0},
                         "B": {"status": "fail", "measured": "b", "value": 2.0},
                         "I": {"status": "info", "measured": "i", "value": None},
                         "C": {"status": "pass", "measured": "c", "value": 3.0}}}

    def run(status="ran", **st):
        return {"name": "m", "status": status, "wall_s": 1.0, "exit_code": 1, "log": "tail",
                "verdicts": {k: {"status": v, "measured": f"{k} now", "value": 0.0} for k, v in st.items()}}

    e = runner.classify(base, run(A="fail", B="fail", I="info", C="pass"))
    assert e["killed"] and [k["id"] for k in e["killed_by"]] == ["A"]  # B failed on the baseline already
    assert e["killed_by"][0]["baseline_measured"] == "a" and e["statuses"] == {"A": "fail", "C": "pass"}
    assert not runner.classify(base, run(A="pass", B="fail", I="info", C="pass"))["killed"]
    assert [k["id"] for k in runner.classify(base, run(A="pass", C="error"))["killed_by"]] == ["C"]
    assert [k["id"] for k in runner.classify(base, run(A="pass"))["killed_by"]] == ["C"]  # a missing verdict: error
    for status in ("timeout", "crashed", "setup-failed"):
        e = runner.classify(base, run(status))
        assert e["killed"] and {k["status"] for k in e["killed_by"]} == {"error"} and e["log"] == "tail"
    m = runner.kill_matrix(base, [runner.classify(base, run(A="fail", C="pass")),
                                  dict(runner.classify(base, run(A="pass", C="pass")), name="n")])
    assert m["requirements"] == ["A", "C"] and m["kills"] == {"A": ["m"], "C": []} and m["kills_nothing"] == ["C"]
    assert m["score"] == 0.5 and m["survived"] == ["n"] and m["baseline_not_passing"] == {"B": "fail", "I": "info"}


def test_a_run_that_hangs_is_killed_with_its_process_group(tmp_path, snapshot):
    code = ("import subprocess, sys, time; subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)']); "
            "time.sleep(120)")
    suite = runner.Suite("sleep", ("-c", code), 2.0)
    res = runner.run_mutant(runner.MutantRun("sleeper", None, suite, str(snapshot), str(tmp_path / "out")))
    assert res["status"] == "timeout" and res["wall_s"] < 30


def test_the_copy_is_what_the_subprocess_imports(snapshot, tmp_path):
    copy = runner.prepare_copy(snapshot, None, tmp_path / "copy")
    env = runner._env(copy, tmp_path / "cache", ())
    assert runner.check_imports(copy, env) == []
    elsewhere = tmp_path / "elsewhere"  # a folder the packages are not in: the check names every one
    elsewhere.mkdir()
    problems = runner.check_imports(elsewhere, env)
    assert len(problems) == len(cat.PACKAGES) and "not from the copy" in problems[0]


# --- the kill-matrix section of the report --------------------------------------------------------

def _section():
    return {"suite": "s", "score": 0.5, "score_without_baseline": 0.5, "requirements": ["A", "B"],
            "kills_nothing": ["B"], "wall_s": 10.0,
            "rows": [{"name": "m1", "group": "plant", "file": "plant/x.py", "models": "a <mistake>", "killed": True,
                      "run": "ran", "wall_s": 3.0, "statuses": {"A": "fail", "B": "pass"},
                      "killed_by": [{"id": "A", "status": "fail", "measured": "2 mm"}]},
                     {"name": "m2", "group": "fmu", "file": "fmus/y.py", "models": "b", "killed": False,
                      "run": "ran", "wall_s": 4.0, "statuses": {"A": "pass", "B": "pass"}, "killed_by": []}]}


def test_the_kill_matrix_section_is_validated():
    from reports.mutants import mutants_problems

    assert mutants_problems(_section()) == []
    bad = _section()
    bad["rows"][1]["killed"] = True
    assert any("killed" in p for p in mutants_problems(bad))
    bad = _section()
    bad["score"] = 1.0
    assert any("score" in p for p in mutants_problems(bad))
    bad = _section()
    bad["rows"][0]["statuses"] = {"A": "fail"}
    assert any("statuses" in p for p in mutants_problems(bad))
    bad = _section()
    bad["rows"][0]["killed_by"][0]["id"] = "Z"
    assert any("column" in p for p in mutants_problems(bad))


def test_the_kill_matrix_is_rendered():
    from reports.html.mutants import _mutants_section
    from reports.mutants import parse_mutants
    from reports.validation import _Checker

    html = _mutants_section(parse_mutants(_section(), _Checker()))
    assert "Mutation score 50.0 %" in html and "SURVIVED" in html and "KILLED" in html
    assert "a &lt;mistake&gt;" in html and "Requirements that kill no mutant: B" in html


def test_the_command_line_lists_the_catalog_and_rejects_unknown_names(capsys):
    from verification.cli import main

    assert main(["mutants", "--list"]) == 0
    out = capsys.readouterr().out
    assert all(m.name in out for m in CATALOG)
    assert main(["mutants", "--only", "no-such-mutant"]) == 2
    assert "unknown mutant" in capsys.readouterr().err
