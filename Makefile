# s2r: make setup | make test | make demo | make bench
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.s2r-setup
export XDG_RUNTIME_DIR ?= /tmp/xdg-runtime
export PYTHONUNBUFFERED := 1

.PHONY: setup test demo bench clean

setup: $(STAMP)

# Idempotent: the venv, torch's CPU build first (a bare `torch` requirement would pull a CUDA build), the project
# with its test and Ray extras, then the system's Vulkan driver if SAPIEN cannot render.
$(STAMP): pyproject.toml scripts/setup_system.sh
	@mkdir -p $(XDG_RUNTIME_DIR)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[test,ray]"
	scripts/setup_system.sh $(PY)
	@$(PY) -c "import cv2, torch, mani_skill, sapien, s2r.tasks; import gymnasium as gym; gym.spec('GraspDice-v1'); print('setup: ok (torch', torch.__version__, ', cv2', cv2.__version__, ')')"
	@touch $(STAMP)

# import-linter first: a broken layer contract fails the suite before any test runs. The tests run in TEST_JOBS
# processes (pytest-xdist): one test at a time leaves part of 2 cores idle (start-up, imports, one-thread Python;
# the figures in docs/decisions.md, 2026-12-23). The Ray tests share one worker (xdist_group), so that one Ray
# cluster runs at a time. `make test TEST_JOBS=0` runs them in this process.
TEST_JOBS ?= 2
test: setup
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q $(if $(filter 0,$(TEST_JOBS)),,-n $(TEST_JOBS) --dist loadgroup)

demo: setup
	$(PY) -m s2r.demo

bench: setup
	$(PY) scripts/bench_env.py

clean:
	rm -rf runs .pytest_cache
