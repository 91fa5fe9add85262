# Toolchain of the isolation-control workspace. Run from the repository root
# (or with `make -C <root>`). Everything it creates stays inside the clone:
#   .venv/    Python 3.11 venv with the pinned ROS 2 Jazzy wheels (requirements.txt)
#   build/ install/ log/   colcon's workspace directories
# Stamp files make a repeated `make setup` a no-op: the venv is reinstalled only
# when requirements.txt changes, the workspace rebuilt only when src/ changes.

SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
.DEFAULT_GOAL := setup

PYTHON ?= python3
ROOT := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
VENV := $(ROOT)/.venv

STAMP_VENV  := .venv/.iso-venv.stamp
STAMP_REQS  := .venv/.iso-requirements.stamp
STAMP_CMAKE := .venv/.iso-cmake-paths.stamp
STAMP_BUILD := install/.iso-build.stamp

# Everything colcon builds from. Directories are listed too, so deleting a
# file (which touches its directory) also triggers a rebuild.
SRC_INPUTS := $(shell find src \( -name __pycache__ -o -name '*.egg-info' -o -name '.*' \) -prune -o -print 2>/dev/null)

# Variables of an outer ROS or colcon environment that must not leak into the build.
CLEAN_ENV := env -u AMENT_PREFIX_PATH -u CMAKE_PREFIX_PATH -u COLCON_PREFIX_PATH \
	-u PYTHONPATH -u LD_LIBRARY_PATH -u ROS_DISTRO -u ROS_VERSION -u ROS_PYTHON_VERSION \
	-u PYTHONDONTWRITEBYTECODE

COLCON_BUILD_ARGS ?=
PYTEST_ARGS ?=
DEMO_ARGS ?=

.PHONY: help setup lint test test-loaded demo demo-offline clean distclean

help:
	@echo "make setup      venv + pinned requirements + colcon build (idempotent)"
	@echo "make lint       ruff over src/ test/ bench/ tools/ (rules in ruff.toml)"
	@echo "make test       setup, lint, then pytest over test/"
	@echo "make test-loaded  the same beside two CPU hogs it starts and stops itself (HOGS=2)"
	@echo "make demo       setup, then the demo over real topics: iso_demo (DEMO_ARGS='...')"
	@echo "make demo-offline  setup, then the same cases without ROS: iso_demo_offline"
	@echo "make clean      remove build/ install/ log/"
	@echo "make distclean  clean, and remove .venv/ and out/"

setup: $(STAMP_BUILD)

$(STAMP_VENV):
	@$(PYTHON) -c 'import sys; v = sys.version_info[:2]; sys.exit(0 if v == (3, 11) else "make setup: $(PYTHON) is Python %d.%d; the ROS 2 Jazzy wheels need 3.11 (make PYTHON=python3.11 ...)" % v)'
	@for tool in cmake cc c++; do command -v $$tool >/dev/null || { echo "make setup: $$tool not found on PATH (iso_interfaces is built with CMake and a C/C++ compiler)" >&2; exit 1; }; done
	@echo "== creating .venv with $$(command -v $(PYTHON)) ($$($(PYTHON) -c 'import platform; print(platform.python_version())'))"
	@rm -rf .venv
	$(PYTHON) -m venv .venv
	@touch .venv/COLCON_IGNORE   # colcon must never crawl the venv's share/*/package.xml
	@touch $@

$(STAMP_REQS): requirements.txt $(STAMP_VENV)
	@echo "== pip install -r requirements.txt (log: .venv/pip-install.log)"
	@.venv/bin/python -m pip install --disable-pip-version-check --no-input -r requirements.txt > .venv/pip-install.log 2>&1 \
		|| { tail -n 30 .venv/pip-install.log >&2; exit 1; }
	@.venv/bin/python -m pip check
	@touch $@

$(STAMP_CMAKE): tools/fix_cmake_paths.py $(STAMP_REQS)
	@.venv/bin/python tools/fix_cmake_paths.py
	@touch $@

$(STAMP_BUILD): $(STAMP_CMAKE) $(SRC_INPUTS)
	@echo "== colcon build"
	@$(CLEAN_ENV) PATH="$(VENV)/bin:$$PATH" VIRTUAL_ENV="$(VENV)" \
		AMENT_PREFIX_PATH="$(VENV)" CMAKE_PREFIX_PATH="$(VENV)" \
		"$(VENV)/bin/colcon" --log-base "$(ROOT)/log" build \
		--base-paths "$(ROOT)/src" --build-base "$(ROOT)/build" --install-base "$(ROOT)/install" \
		--event-handlers console_direct- $(COLCON_BUILD_ARGS)
	@touch $@

lint: setup
	@echo "== ruff check (ruff.toml)"
	@.venv/bin/ruff check --quiet src test bench tools

test: setup lint
	@set +e; source ./env.sh || exit 1; \
	python -m pytest $(PYTEST_ARGS); rc=$$?; \
	if [ $$rc -eq 5 ]; then echo "make test: pytest collected no tests (exit 5): failing" >&2; fi; \
	exit $$rc

HOGS ?= 2
test-loaded: setup lint
	@set +e; source ./env.sh || exit 1; \
	python3 tools/with_cpu_hogs.py --hogs $(HOGS) -- python -m pytest $(PYTEST_ARGS)

demo: setup
	@set +e; source ./env.sh || exit 1; set -e; iso_demo $(DEMO_ARGS)

demo-offline: setup
	@set +e; source ./env.sh || exit 1; set -e; iso_demo_offline $(DEMO_ARGS)

clean:
	rm -rf build install log

distclean: clean
	rm -rf .venv out .pytest_cache
