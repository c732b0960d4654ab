# mjpid: two commands on a fresh machine.
#   make demo   set up .venv, then run the main job (train/demo.py, ~5.6 min; ~7 with the setup)
#   make test   set up .venv, then run the tests (~6 min, ~7.5 with the setup; the slow end-to-end ones: make test-slow)
# The CPU build of torch is installed first so that no CUDA build is pulled in.

VENV    ?= .venv
PYTHON  ?= python3
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.mjpid-installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test test-slow lint format clean leaderboard scorecard

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev,sb3,ray,tensorboard]'
	touch $@

demo: setup
	$(PY) train/demo.py --out out/demo-$$(date +%Y%m%d-%H%M%S)

test: setup
	$(PY) -m pytest -q -m "not slow"

# Long end-to-end runs (CI runs them too); exit 5 means none are selected, which is fine.
test-slow: setup
	$(PY) -m pytest -q -m slow || [ $$? -eq 5 ]

# docs/leaderboard.md from the committed scorecards (docs/benchmark.md); `make scorecard
# SPEC=...` benchmarks one controller (~4 min), adds its scorecard and regenerates it.
leaderboard: setup
	$(PY) train/leaderboard.py

scorecard: setup
	$(PY) train/leaderboard.py --add $(SPEC)

lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

clean:
	rm -rf $(VENV) out .pytest_cache
