# hsr-curate — two commands a user needs: `make demo` and `make test`.
# Both bootstrap .venv/ from Python 3.12 (pyenv's, which is not first on PATH) and the Debian
# libraries the project needs at run time, once; re-running is fast when nothing changed.

SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SYS   := $(VENV)/.sysdeps
export OMP_WAIT_POLICY ?= PASSIVE
export SVT_LOG ?= 1
export HF_HUB_OFFLINE ?= 1
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl
# torch + lerobot take ~40 s to import without bytecode caches: let Python write them.
unexport PYTHONDONTWRITEBYTECODE

# Python 3.12: $PYTHON312, then pyenv's 3.12.x, then python3.12 on PATH.
PYTHON312 ?= $(shell \
  for c in "$$(pyenv root 2>/dev/null)"/versions/3.12*/bin/python "$$HOME"/.pyenv/versions/3.12*/bin/python \
           /root/.pyenv/versions/3.12*/bin/python "$$(command -v python3.12)"; do \
    [ -x "$$c" ] && "$$c" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' 2>/dev/null && { echo "$$c"; break; }; \
  done)

# Debian runtime libraries: FFmpeg (torchcodec video decoding), EGL/OSMesa (MuJoCo offscreen).
DEB_PKGS := libavcodec59 libavformat59 libavutil57 libswscale6 libswresample4 libavdevice59 libavfilter8 \
            libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6

.PHONY: demo test lint bench setup clean help

help:
	@echo "make demo   # run the main job end to end on the embedded benchmark"
	@echo "make test   # run the test suite"

setup: $(STAMP) $(SYS)

$(VENV)/bin/python:
	@[ -n "$(PYTHON312)" ] || { echo "error: Python 3.12 not found (install it with pyenv, or set PYTHON312=/path/to/python3.12)"; exit 1; }
	$(PYTHON312) -m venv $(VENV)

$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install -q --disable-pip-version-check uv || true
	if [ -x $(VENV)/bin/uv ]; then \
	  $(VENV)/bin/uv pip install -q --compile-bytecode --python $(PY) -e ".[dev]"; \
	else \
	  $(PY) -m pip install -q -e ".[dev]"; \
	fi
	@touch $@

$(SYS):
	@missing=""; for lib in libavcodec.so.59 libavformat.so.59 libswscale.so.6 libEGL.so.1 libOSMesa.so.8; do \
	  ldconfig -p | grep -q "$$lib" || missing="$$missing $$lib"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing Debian runtime libraries (missing:$$missing)"; \
	  SUDO=$$( [ "$$(id -u)" = 0 ] || echo sudo ); \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $(DEB_PKGS) >/dev/null; \
	fi
	@mkdir -p $(VENV) && touch $@

# the suite runs in one process: that is how CI has passed it. TEST_JOBS=2 runs it on two
# pytest-xdist workers instead, whole files per worker in the order tests/conftest.py gives, and a
# crashed worker ends the run (left to replace it, xdist can wait forever). The parallel run left
# CI waiting past its 90-minute limit once, cause not found, so it is opt-in.
TEST_JOBS ?= 1
XDIST = $(if $(filter-out 1,$(TEST_JOBS)),-n $(TEST_JOBS) --dist loadfile --no-loadscope-reorder --max-worker-restart 0)

test: $(STAMP) $(SYS)
	$(PY) -m pytest -q $(XDIST)

lint: $(STAMP)
	$(VENV)/bin/ruff check hsr_curate tests benchmarks examples
	$(VENV)/bin/ruff format --check hsr_curate tests benchmarks examples

RECORD := docs/results/paper-cpu/results.csv

demo: $(STAMP) $(SYS)
	$(VENV)/bin/hsr-curate bench --preset demo --out runs/demo $$( [ -f $(RECORD) ] && echo --compare $(RECORD) )

bench: $(STAMP) $(SYS)
	for b in benchmarks/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) runs .pytest_cache
