# The two commands of the README.  Each creates .venv when missing and installs the
# package with its test extra before running.  demo and report pass --force: each
# replaces its own earlier outputs (results/demo/, results/ and REPORT.md's generated
# section), so running it again just works; by hand, aspace-jax refuses to overwrite.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test report bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null
	$(PY) -m pip install -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/aspace-jax demo --out results/demo --force

test: $(STAMP)
	$(PY) -m pytest -q

report: $(STAMP)
	$(VENV)/bin/aspace-jax report --force --report REPORT.md

bench: $(STAMP)
	$(PY) benchmarks/bench_sync.py
	$(PY) benchmarks/bench_tracker.py

clean:
	rm -rf $(VENV) results .pytest_cache
