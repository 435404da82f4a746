# `make demo` and `make test` each set up everything they need on first use:
# Debian packages for headless rendering, .venv, and the project itself.
VENV    ?= .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed-stamp
PYTEST_ARGS ?=

export MUJOCO_GL ?= egl
export PREFECT_SERVER_ANALYTICS_ENABLED ?= false

.PHONY: demo test test-fast lint setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/system_deps.sh
	@bash scripts/system_deps.sh
	@test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	# The CPU build of torch first, so that no dependency pulls a multi-GB CUDA build.
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e '.[dev]'
	@touch $@

# A failed scene is data (see data/demo/manifest.parquet), so the report is written either way.
demo: $(STAMP)
	-$(VENV)/bin/imengine build --manifest assets/manifests/demo.yaml --out data/demo
	$(VENV)/bin/imengine report data/demo
	@echo "Prefect UI: $(VENV)/bin/imengine ui   (open the URL it prints; builds made while it is up show there)"

test: $(STAMP)
	$(VENV)/bin/pytest -q $(PYTEST_ARGS)

# ruff (E, F, I, B, BLE) over the repository and mypy over imengine_core, as configured in pyproject.toml.
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

test-fast: $(STAMP)
	$(VENV)/bin/pytest -q -m "not slow" $(PYTEST_ARGS)

clean:
	rm -rf $(VENV) .cache data
