# The two commands of the README.  Each creates .venv when missing and installs the
# package with its test extra before running.  demo and report pass --force: each
# replaces its own earlier outputs (results/demo/, results/ and REPORT.md's generated
# section), so running it again just works; by hand, aspace-jax refuses to overwrite.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test report bench docs clean video-env

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null
	$(PY) -m pip install -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/aspace-jax demo --out results/demo --force

# test files are spread over TEST_WORKERS processes (pytest-xdist), each file whole on one
# so its module fixtures are built once; TEST_WORKERS=0 runs everything in this process
TEST_WORKERS ?= 2

# lint and format check first (ruff, configured in pyproject.toml), then the suite
LINTED := aspace_jax tests benchmarks

test: $(STAMP)
	$(PY) -m ruff check $(LINTED)
	$(PY) -m ruff format --check $(LINTED)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# the API reference from the docstrings, into docs/api/ (git-ignored); the suite's
# tests/test_docs.py fails on a backticked reference that resolves to nothing
docs: $(STAMP)
	$(PY) -m pip install -q -e '.[docs]'
	MPLBACKEND=Agg $(PY) -m pdoc --docformat markdown -o docs/api aspace_jax

# MediaPipe Pose for `aspace-jax detect` in an environment of its own: mediapipe 0.10.21
# (the release that carries its pose model, so it runs offline) needs numpy < 2 and this
# package's JAX numpy >= 2.  `detect` and the video tests find it at .venv-video.
VIDEO_VENV := .venv-video
video-env: $(VIDEO_VENV)/.installed

$(VIDEO_VENV)/.installed:
	test -x $(VIDEO_VENV)/bin/python || $(PYTHON) -m venv $(VIDEO_VENV)
	$(VIDEO_VENV)/bin/pip install -q --upgrade pip
	$(VIDEO_VENV)/bin/pip install -q 'mediapipe==0.10.21'
	touch $@

report: $(STAMP)
	$(VENV)/bin/aspace-jax report --force --report REPORT.md

bench: $(STAMP)
	$(PY) benchmarks/bench_sync.py
	$(PY) benchmarks/bench_tracker.py

clean:
	rm -rf $(VENV) results .pytest_cache docs/api
