# make verify : the main job (creates .venv if missing, installs, runs the full verification:
#               out/verify/report.html, verdicts.json, *.mcap, junit.xml; exit 1 if a requirement fails)
# make test   : the test suite (same environment)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.jetcub-installed
OUT    ?= out

.PHONY: install verify test bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

verify: $(STAMP)
	$(BIN)/jetcub verify --out $(OUT)/verify --junit $(OUT)/verify/junit.xml

test: $(STAMP)
	HYPOTHESIS_PROFILE=ci $(BIN)/python -m pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_plant.py
	$(BIN)/python benchmarks/bench_model.py
	$(BIN)/python benchmarks/bench_closed_loop.py
	$(BIN)/python benchmarks/bench_fmu.py

clean:
	rm -rf $(VENV) $(OUT) fmus/build .pytest_cache
