# make verify : the main job (creates .venv if missing, installs, runs the full verification:
#               out/verify/report.html, verdicts.json, *.mcap, junit.xml) and prints one line with
#               jetcub's exit code: 0 all pass, 1 a requirement failed (both: make succeeds — the
#               verdicts are in the report), 2 usage, 3 not measured / an output failed (make fails)
# make test   : the test suite (same environment)
# make lint   : ruff over every package, mypy over the five packages (rules in pyproject.toml)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.jetcub-installed
OUT    ?= out

.PHONY: install verify test lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

verify: $(STAMP)
	@$(BIN)/jetcub verify --out $(OUT)/verify --junit $(OUT)/verify/junit.xml; rc=$$?; \
	case $$rc in 0) what="every requirement passes";; 1) what="a requirement failed";; \
	  2) what="usage or configuration error";; 3) what="a requirement could not be measured or an output failed";; \
	  *) what="interrupted or killed";; esac; \
	echo "make verify: jetcub verify exited with $$rc ($$what); report: $(OUT)/verify/report.html"; \
	if [ $$rc -ge 2 ]; then exit $$rc; fi

test: $(STAMP)
	HYPOTHESIS_PROFILE=ci $(BIN)/python -m pytest

lint: $(STAMP)
	$(BIN)/ruff check plant controller fmus verification reports tests benchmarks examples
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_plant.py --json $(OUT)/bench/plant.json
	$(BIN)/python benchmarks/bench_model.py --json $(OUT)/bench/model.json
	$(BIN)/python benchmarks/bench_closed_loop.py --json $(OUT)/bench/closed_loop.json
	$(BIN)/python benchmarks/bench_fmu.py --json $(OUT)/bench/fmu.json
	@$(BIN)/python benchmarks/goals.py --bench $(OUT)/bench --verify $(OUT)/verify --quick $(OUT)/verify-quick

clean:
	rm -rf $(VENV) $(OUT) fmus/build .pytest_cache
