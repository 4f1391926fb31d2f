# One command per job: `make report` (the study), `make test` (the suite).
# Both create or update the project's own virtual environment first.
SHELL := bash
.DELETE_ON_ERROR:
.SUFFIXES:

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
VENV_OK := $(VENV)/.installed
CONFIG ?= configs/paper.toml
REPORTS ?= reports
STAMPS := $(REPORTS)/.stamps
# where the Monte Carlo runs execute (empty: $$FLEXSTUDY_SCHEDULER, else the config, else a local cluster)
SCHEDULER ?=
SRC := $(shell find design verify -name '*.py' 2>/dev/null | sort)
export OPENBLAS_NUM_THREADS ?= 1
export OMP_NUM_THREADS ?= 1

.PHONY: all report montecarlo test verify bench lint venv clean-report help
all: report

help:
	@echo "make report   build the study report in \$$(REPORTS) from \$$(CONFIG)"
	@echo "make test     run the test suite (includes the certificate gate)"
	@echo "make montecarlo  the Monte Carlo stage alone (SCHEDULER=serial|tcp://host:port)"
	@echo "make verify   exit non-zero if a required certificate does not hold"
	@echo "make bench    run the benchmarks"
	@echo "variables: CONFIG=$(CONFIG) REPORTS=$(REPORTS)"

venv: $(VENV_OK)
$(VENV_OK): pyproject.toml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check --upgrade pip
	$(PY) -m pip install -q --disable-pip-version-check -e '.[test]'
	@touch $@

# Pipeline stages: each target is the stage's stamp; the stage itself skips
# its work when the hash of what it reads is unchanged (verify/pipeline.py).
# $(1) = stage, $(2) = upstream stages.
define stage_rule
$(STAMPS)/$(1).json: $(VENV_OK) $(CONFIG) $(SRC) $(foreach u,$(2),$(STAMPS)/$(u).json)
	$(PY) -m verify run $(1) --config $(CONFIG) --out $(REPORTS) $(if $(SCHEDULER),--scheduler $(SCHEDULER))
endef
# STAGES-BEGIN (kept equal to verify.pipeline.STAGES by a test)
$(eval $(call stage_rule,model,))
$(eval $(call stage_rule,fuzzy,))
$(eval $(call stage_rule,simulate,))
$(eval $(call stage_rule,certificates,))
$(eval $(call stage_rule,sweep,certificates))
$(eval $(call stage_rule,montecarlo,))
# listed longest chain first, so that make -j2 starts certificates (-> sweep) at once
$(eval $(call stage_rule,report,certificates simulate sweep montecarlo model fuzzy))
# STAGES-END

REPORT_TARGET := $(STAMPS)/report.json
# Independent stages run two at a time (this is a 2-core machine); each
# stage then keeps BLAS to one thread so the two do not oversubscribe.
report: $(VENV_OK)
	@$(PY) -m verify.stampcheck $(REPORTS)
	@$(MAKE) --no-print-directory -j2 $(REPORT_TARGET)

montecarlo: $(VENV_OK)
	@$(PY) -m verify.stampcheck $(REPORTS)
	@$(MAKE) --no-print-directory $(STAMPS)/montecarlo.json

verify: $(VENV_OK)
	$(PY) -m verify check --config $(CONFIG) --out $(REPORTS)

test: $(VENV_OK)
	$(PY) -m pytest -q

bench: $(VENV_OK)
	$(PY) bench/run.py

lint: $(VENV_OK)
	$(VENV)/bin/ruff check .

clean-report:
	rm -rf $(STAMPS) $(REPORTS)/tables $(REPORTS)/figures $(REPORTS)/README.md $(REPORTS)/report.html
