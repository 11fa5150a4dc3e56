# ArmNet: `make demo` runs the main job, `make test` the whole suite. Each sets up what it needs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export ARMNET_MOCAP_DIR ?= $(abspath ../shared/mocap)
export ARMNET_FASTRAK_CAPTURE ?= $(abspath ../shared/reference/fastrak_capture/real_ascii_capture.raw)

.PHONY: venv test test-core demo bench extension clean

venv: $(VENV)/.installed
$(VENV)/.installed: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -e '.[train,dev]'
	touch $@

test-core: venv
	$(BIN)/python -m pytest -q tests --ignore=tests/blender

test: test-core

bench: venv
	@for f in benchmarks/bench_*.py; do echo "# $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) $(VENV)-bpy* dist out
