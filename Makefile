# The two commands of the README's Quickstart, each from a fresh clone:
#   make reproduce   set up .venv, then the main job: srm reproduce --out runs/default
#   make test        set up .venv, then the test command: ruff check, ruff format --check,
#                    pytest -q -n 2 --dist loadfile
# Set-up is idempotent: stamp files inside .venv record what is installed, so a second call
# reuses the environment and reinstalls only when pyproject.toml, setup.py or the native plugin's
# sources changed.

SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV ?= .venv
TORCH_VERSION ?= 2.13.0
# Where torch comes from. A bare `pip install torch` from PyPI pulls the multi-GB CUDA build, so
# where no CUDA device is present (no nvidia-smi) the default is PyTorch's own CPU wheel index.
# Empty: pip's own configuration (PyPI, or whatever index pip is set up to use).
ifeq ($(origin TORCH_INDEX),undefined)
TORCH_INDEX := $(if $(shell command -v nvidia-smi 2>/dev/null),,https://download.pytorch.org/whl/cpu)
endif
OUT ?= runs/default
REPRODUCE_ARGS ?=
# Two test workers (pytest-xdist), each test file on one of them so its module fixtures run once:
# the suite's heaviest runs use two processes of their own, so more workers than cores buy little.
PYTEST_ARGS ?= -q -n 2 --dist loadfile

# The recipes run inside the venv, as after `source .venv/bin/activate`.
SYSTEM_PYTHON := $(PYTHON)
export VIRTUAL_ENV := $(abspath $(VENV))
export PATH := $(VIRTUAL_ENV)/bin:$(PATH)
export PIP_DISABLE_PIP_VERSION_CHECK := 1
export MPLBACKEND ?= Agg

TORCH_STAMP := $(VENV)/.stamp-torch-$(TORCH_VERSION)
INSTALL_STAMP := $(VENV)/.stamp-install
CONTROL_STAMP := $(VENV)/.stamp-python-control
INSTALL_INPUTS := pyproject.toml setup.py twin/native/build.py twin/native/srm_hysteresis.c

.PHONY: help setup reproduce test lint reinstall clean

help:
	@echo "make reproduce   set up $(VENV), then srm reproduce --out $(OUT) $(REPRODUCE_ARGS)"
	@echo "make test        set up $(VENV), then ruff check, ruff format --check, pytest $(PYTEST_ARGS)"
	@echo "make setup       only the set-up ($(VENV): torch $(TORCH_VERSION), pip install -e \".[dev]\")"
	@echo "make reinstall   reinstall the project (rebuilds the native plugin, e.g. after installing gcc)"
	@echo "make clean       remove $(VENV)"
	@echo "torch index: $(if $(TORCH_INDEX),$(TORCH_INDEX),pip's own configuration)"

$(VENV)/bin/python:
	$(SYSTEM_PYTHON) -m venv $(VENV)

# torch first, from TORCH_INDEX: the project's own `torch>=2.4` is then already satisfied.
$(TORCH_STAMP): | $(VENV)/bin/python
	python -m pip install -q torch==$(TORCH_VERSION) $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	touch $@

# The install compiles the native srm.hysteresis plugin (C compiler needed; without one the
# install succeeds and the twin runs the Python element). The last line says which it got.
$(INSTALL_STAMP): $(INSTALL_INPUTS) $(TORCH_STAMP)
	python -m pip install -e ".[dev]"
	python -c 'import mujoco; from srm.twin import plugin; print("native srm.hysteresis plugin:", \
	plugin.library_path() if plugin.load() else "not built, the twin runs the Python element")'
	touch $@

setup: $(INSTALL_STAMP)

reproduce: setup
	srm reproduce --out $(OUT) $(REPRODUCE_ARGS)

# python-control (import name control) installs and imports beside this project, from the
# repository root too, where our control/ folder sits: the tests then run with it present.
$(CONTROL_STAMP): $(INSTALL_STAMP)
	python -m pip install -q control
	touch $@

lint: setup
	ruff check .
	ruff format --check .

test: $(CONTROL_STAMP) lint
	python -c 'import control, srm.control.baseline as b; \
	assert hasattr(control, "TransferFunction"), control.__file__; \
	assert b.__file__.endswith("control/baseline.py"), b.__file__; \
	print(f"python-control {control.__version__} and srm.control import side by side")'
	pytest $(PYTEST_ARGS)

reinstall:
	rm -f $(INSTALL_STAMP) $(CONTROL_STAMP)
	$(MAKE) setup

clean:
	rm -rf $(VENV)
