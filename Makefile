# One command per job: `make report` (the study), `make test` (the suite).
# Both create or update the project's own virtual environment first.
SHELL := bash
.DELETE_ON_ERROR:
.SUFFIXES:

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
VENV_OK := $(VENV)/.installed
# Exact versions with hashes of everything installed (runtime, test extra and
# the build backend); `make lock` refreshes it from pyproject.toml.
LOCK := requirements.lock
LOCK_VENV := .venv-lock
PIP := $(PY) -m pip --disable-pip-version-check
CONFIG ?= configs/paper.toml
REPORTS ?= reports
STAMPS := $(REPORTS)/.stamps
# where the Monte Carlo runs execute (empty: $$FLEXSTUDY_SCHEDULER, else the config, else a local cluster)
SCHEDULER ?=
SRC := $(shell find design verify -name '*.py' 2>/dev/null | sort)
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: all report montecarlo test verify bench lint venv lock golden clean-report help
all: report

help:
	@echo "make report   build the study report in $(REPORTS) from $(CONFIG)"
	@echo "make test     run the test suite (includes the certificate gate)"
	@echo "make verify   fail if a required certificate does not hold (make exits 2;"
	@echo "              python -m verify check itself exits 1, or 2 on an error)"
	@echo "make montecarlo  the Monte Carlo stage alone (SCHEDULER=serial|tcp://host:port)"
	@echo "make bench    run the benchmarks"
	@echo "make lint     check the code with ruff"
	@echo "make lock     re-resolve $(LOCK) from pyproject.toml (LOCK_FLAGS=--upgrade for newest)"
	@echo "make golden   regenerate $(GOLDEN) (the reduced study's tables) and show the diff"
	@echo "make clean-report  delete the generated report in $(REPORTS) (stamps, tables, figures)"
	@echo "variables: CONFIG=$(CONFIG) REPORTS=$(REPORTS) SCHEDULER=$(SCHEDULER)"
	@echo "           FLEXSTUDY_PROGRESS=bar|lines|off (stages run with 'lines': whole tagged lines)"

venv: $(VENV_OK)
# Only what the lock names, checked against its hashes; then the project itself,
# built with the locked setuptools (no isolated build env fetching another one).
$(VENV_OK): $(LOCK) pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@echo "installing dependencies from $(LOCK) into $(VENV) (about a minute)..."
	@$(PIP) install -q --require-hashes -r $(LOCK)
	@echo "installing the project itself (editable)..."
	@$(PIP) install -q --no-deps --no-build-isolation -e .
	@touch $@
	@echo "$(VENV) is ready"

# pip-compile (pip-tools) in a venv of its own, so that the project's venv
# holds exactly the lock. It reads pip's configured indexes, so the hashes are
# those of the files pip will download.
LOCK_FLAGS ?=
lock:
	@test -x $(LOCK_VENV)/bin/pip-compile || { $(PYTHON) -m venv $(LOCK_VENV) && \
	  $(LOCK_VENV)/bin/pip install -q --disable-pip-version-check 'pip-tools==7.7.0'; }
	CUSTOM_COMPILE_COMMAND="make lock" $(LOCK_VENV)/bin/pip-compile -q --generate-hashes \
	  --allow-unsafe --extra test --build-deps-for editable --strip-extras \
	  --no-emit-index-url --no-emit-find-links $(LOCK_FLAGS) -o $(LOCK) pyproject.toml

# Every stage depends on the config file; without this rule a missing one
# gives make's own "No rule to make target".
$(CONFIG):
	@echo "error: config file '$@' not found (CONFIG=$(CONFIG)); see configs/ for examples" >&2
	@exit 2

# Pipeline stages: each target is the stage's stamp; the stage itself skips
# its work when the hash of what it reads is unchanged (verify/pipeline/runner.py).
# $(1) = stage, $(2) = upstream stages.
# Under `make -j2` two stages run at once and write to one terminal. Each runs with
# FLEXSTUDY_PROGRESS=lines (verify/common/progress.py): its progress (step, count, ETA) and
# messages come as whole lines tagged [stage], each written in one call, at most one
# per bar every 10 s, and a heartbeat with the time the stage took last time after 15
# silent seconds -- live, and never cut by the other stage's lines (make's
# --output-sync would hold a stage's output until it ends). An explicit
# FLEXSTUDY_PROGRESS in the environment wins.
# The OpenBLAS kernel is pinned (Haswell on x86-64 with AVX2) by `python -m verify` itself
# (verify/__main__.py): a solver's path, hence an optimised design and a bound's last digits,
# depends on it, so every entry point -- make report, make verify, a direct call -- agrees
# with the committed report. BLAS_CORETYPE=<kernel> overrides it here.
define stage_rule
$(STAMPS)/$(1).json: $(VENV_OK) $(CONFIG) $(SRC) $(foreach u,$(2),$(STAMPS)/$(u).json)
	@echo "[$(1)] started"
	@FLEXSTUDY_PROGRESS=$$$${FLEXSTUDY_PROGRESS:-lines} $(if $(BLAS_CORETYPE),OPENBLAS_CORETYPE=$(BLAS_CORETYPE)) $(PY) -m verify run $(1) --config $(CONFIG) --out $(REPORTS) $(if $(SCHEDULER),--scheduler $(SCHEDULER))
endef
# STAGES-BEGIN (kept equal to verify.pipeline.runner.STAGES by a test)
$(eval $(call stage_rule,model,))
$(eval $(call stage_rule,fuzzy,))
$(eval $(call stage_rule,design,))
$(eval $(call stage_rule,simulate,design))
$(eval $(call stage_rule,certificates,design))
$(eval $(call stage_rule,gate,certificates design))
$(eval $(call stage_rule,truncation,design))
$(eval $(call stage_rule,sweep,certificates design))
$(eval $(call stage_rule,limit,sweep))
$(eval $(call stage_rule,montecarlo,design))
# listed longest chain first, so that make -j2 starts design -> certificates (-> sweep) at once
$(eval $(call stage_rule,report,certificates gate simulate sweep limit montecarlo truncation model fuzzy design))
# STAGES-END

REPORT_TARGET := $(STAMPS)/report.json
# Independent stages run two at a time (this is a 2-core machine); each
# stage then keeps BLAS to one thread so the two do not oversubscribe.
# The gate stage (every holding certificate's proof re-checked on the study) runs before
# the report stage, which prints what the gate proved (not the table's holds flags).
# stampcheck drops stamps not sealed for the current config and code (and waits for none:
# a stage another run is writing is left to it; the stage runner locks each stage).
report: $(VENV_OK) $(CONFIG)
	@$(PY) -m verify.pipeline.stampcheck $(REPORTS) $(CONFIG)
	@$(MAKE) --no-print-directory -j2 $(REPORT_TARGET)
	@echo "report: $(abspath $(REPORTS))/report.html (open in a browser; the long tables on appendix.html) and $(abspath $(REPORTS))/README.md (appendix.md)"

montecarlo: $(VENV_OK) $(CONFIG)
	@$(PY) -m verify.pipeline.stampcheck $(REPORTS) $(CONFIG)
	@$(MAKE) --no-print-directory $(STAMPS)/montecarlo.json

# The gate exits 1 when a required certificate does not hold; GNU make reports
# any failed recipe as "Error 1" and itself always exits 2 then.
verify: $(VENV_OK)
	$(PY) -m verify check --config $(CONFIG) --out $(REPORTS)

test: $(VENV_OK)
	$(PY) -m pytest -q -n 2

bench: $(VENV_OK)
	$(PY) bench/run.py

lint: $(VENV_OK)
	$(VENV)/bin/ruff check .

# The reduced study's tables, regenerated from scratch, as tests/e2e/test_golden.py expects
# them; review `git diff $(GOLDEN)` before committing. The OpenBLAS kernel is pinned (the
# solver's path, hence an optimised bound's last digits, depends on it) to one every x86-64
# machine with AVX2 has.
GOLDEN := tests/data/reduced_tables
GOLDEN_CONFIG := tests/data/reduced.toml
GOLDEN_CORETYPE ?= Haswell
golden: $(VENV_OK)
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	  OPENBLAS_CORETYPE=$(GOLDEN_CORETYPE) FLEXSTUDY_SCHEDULER=serial \
	    $(PY) -m verify all --config $(GOLDEN_CONFIG) --out "$$tmp" && \
	  OPENBLAS_CORETYPE=$(GOLDEN_CORETYPE) $(PY) -m verify check --config $(GOLDEN_CONFIG) --out "$$tmp" > /dev/null && \
	  rm -rf $(GOLDEN) && mkdir -p $(GOLDEN) && cp "$$tmp"/tables/*.csv "$$tmp"/tables/*.json $(GOLDEN)/ && \
	  git --no-pager diff --stat -- $(GOLDEN); git status --short -- $(GOLDEN)

clean-report:
	rm -rf $(STAMPS) $(REPORTS)/tables $(REPORTS)/figures $(REPORTS)/README.md $(REPORTS)/report.html $(REPORTS)/appendix.md $(REPORTS)/appendix.html
