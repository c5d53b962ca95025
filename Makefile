# stmarray: one Makefile that does all set-up on a fresh Debian 12 machine.
#
#   make demo    install what is missing, build, run the main job on the simulated array
#   make test    install what is missing, build, run ctest (no full benchmarks) and pytest
#
# Every target is idempotent: system packages are only installed when missing, the venv is
# only rebuilt when requirements.txt changes, and CMake/Ninja rebuild only what changed.

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c

BUILD_DIR ?= build
BUILD_TYPE ?= Release
VENV ?= .venv
JOBS ?= $(shell nproc 2>/dev/null || echo 2)
# The build runs where it is used (here and in CI), so tune for this CPU; NATIVE=OFF for
# portable binaries. Results do not depend on it: no -ffast-math, no FP contraction (ISO C++).
NATIVE ?= ON
# Debian's own interpreter: python3-dev provides its headers. Fall back to what is on PATH.
SYSTEM_PYTHON ?= $(shell test -x /usr/bin/python3 && echo /usr/bin/python3 || command -v python3)

APT_PACKAGES := cmake ninja-build g++ pkg-config libeigen3-dev cyclonedds-dev cyclonedds-tools \
	libopencv-core-dev libopencv-imgproc-dev libgtest-dev libsqlite3-dev python3-dev python3-venv

PY := $(VENV)/bin/python
STAMP_DIR := .setup
SYSTEM_STAMP := $(STAMP_DIR)/system.stamp
VENV_STAMP := $(VENV)/.requirements.stamp
CONFIGURE_STAMP := $(BUILD_DIR)/build.ninja
OUT_DIR ?= out

.PHONY: all demo test build system venv configure benchmark clean distclean format

all: build

# --- system packages ------------------------------------------------------------------------
$(SYSTEM_STAMP): Makefile
	@missing=""; \
	for p in $(APT_PACKAGES); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" -ne 0 ]; then \
	    echo "stmarray: missing system packages:$$missing"; \
	    echo "          run: sudo apt-get install -y$$missing"; exit 1; \
	  fi; \
	  echo "stmarray: installing$$missing"; \
	  export DEBIAN_FRONTEND=noninteractive; \
	  apt-get update -qq && apt-get install -y -qq --no-install-recommends $$missing; \
	fi
	@mkdir -p $(STAMP_DIR) && touch $@

system: $(SYSTEM_STAMP)

# --- Python virtual environment -------------------------------------------------------------
$(VENV_STAMP): requirements.txt $(SYSTEM_STAMP)
	@test -x $(PY) || $(SYSTEM_PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt
	@touch $@

venv: $(VENV_STAMP)

# --- CMake configure and build --------------------------------------------------------------
$(CONFIGURE_STAMP): CMakeLists.txt $(VENV_STAMP)
	cmake -S . -B $(BUILD_DIR) -G Ninja -DCMAKE_BUILD_TYPE=$(BUILD_TYPE) -DSTMARRAY_NATIVE=$(NATIVE) \
	  -DPython_EXECUTABLE="$(abspath $(PY))" \
	  -Dpybind11_DIR="$$($(PY) -m pybind11 --cmakedir)"

configure: $(CONFIGURE_STAMP)

build: $(CONFIGURE_STAMP)
	cmake --build $(BUILD_DIR) -j $(JOBS)

# --- the two commands -----------------------------------------------------------------------
demo: build
	@mkdir -p $(OUT_DIR)
	PYTHONPATH="$(abspath $(BUILD_DIR))/python" $(PY) -m stmarray demo --out $(OUT_DIR)

test: build
	@status=0; \
	ctest --test-dir $(BUILD_DIR) -LE '^benchmark$$' --output-on-failure -j $(JOBS) || status=1; \
	PYTHONPATH="$(abspath $(BUILD_DIR))/python" STMARRAY_BUILD_DIR="$(abspath $(BUILD_DIR))" \
	  $(PY) -m pytest -q tests/python || status=1; \
	exit $$status

# Full benchmarks (long); results land in $(BUILD_DIR)/benchmarks/*.json.
benchmark: build
	ctest --test-dir $(BUILD_DIR) -L '^benchmark$$' --output-on-failure

format:
	@command -v clang-format >/dev/null && find core sim multiplexer tips python/bindings tests \
	  \( -name '*.hpp' -o -name '*.cpp' \) -print0 | xargs -0 clang-format -i || true

clean:
	rm -rf $(BUILD_DIR) $(OUT_DIR)

distclean: clean
	rm -rf $(VENV) $(STAMP_DIR)
