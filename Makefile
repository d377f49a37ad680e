# femld: `make demo` runs the Fig. 3 example, `make test` runs lint and the test suite.
# Each target creates .venv and installs femld with what it needs.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo test test-validate opensees-reference lint format bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,plot,sweep,record,validation]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) examples/fig3_single_filament.py --quick --out figures/fig3_single_filament.png
	@echo "demo figure: figures/fig3_single_filament.png"

lint: $(STAMP)
	$(VENV)/bin/ruff check femld tests examples benchmarks
	$(VENV)/bin/ruff format --check femld tests examples benchmarks

format: $(STAMP)
	$(VENV)/bin/ruff format femld tests examples benchmarks
	$(VENV)/bin/ruff check --fix femld tests examples benchmarks

test: lint
	HYPOTHESIS_PROFILE=ci FEMLD_REQUIRE_VALIDATION=1 $(PY) -m pytest -q

test-validate: $(STAMP)
	HYPOTHESIS_PROFILE=ci $(PY) -m pytest -q -m validate

# FEMLD_REQUIRE_VALIDATION (above) fails the OpenSees tests where openseespy is not installed;
# where it is installed but cannot load they skip and the committed reference below still runs
# the comparison.  Rewrite that reference after a change to the networks or the OpenSees export:
opensees-reference: $(STAMP)
	$(PY) -m femld.validation.make_reference --out tests/data/opensees_reference.json

bench: $(STAMP)
	$(PY) benchmarks/bench_step.py

clean:
	rm -rf $(VENV) figures .pytest_cache .ruff_cache .hypothesis
