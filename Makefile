# ArmNet: `make demo` runs the main job, `make test` the whole suite. Each sets up what it needs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export ARMNET_MOCAP_DIR ?= $(abspath ../shared/mocap)
export ARMNET_FASTRAK_CAPTURE ?= $(abspath ../shared/reference/fastrak_capture/real_ascii_capture.raw)
# the Blender Train step's training environment (tests/blender/test_training_loop.py)
export ARMNET_TRAINING_PYTHON ?= $(abspath $(BIN)/python)

.PHONY: venv test test-core test-core-np1 demo bench clean

venv: $(VENV)/.installed
$(VENV)/.installed: pyproject.toml training/pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -e '.[dev]' -e ./training
	touch $@

# Core and training tests on numpy 2 (the training environment).
test-core: venv
	$(BIN)/python -m pytest -q tests

# The same core tests on Blender's numpy 1.26 line (armnet must work on both); PyTorch tests are not collected.
test-core-np1: bpy-envs
	$(VENV)-bpy45/bin/python -P -m pytest -q tests --ignore=tests/blender

test: test-core test-core-np1 test-blender

# The main job: build and install the extension into headless Blender 4.5, stream the emulated FASTRAK (built-in
# thesis task motion) through the real serial path with the shipped model, record a take, bake it, out/demo.blend.
demo: demo-blender

bench: venv extension
	@for f in benchmarks/bench_*.py; do echo "# $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) $(VENV)-bpy* dist out

# --- Blender: bpy (Blender as a Python module) venvs, the extension zip(s), tests under each Blender ---
# Two venvs, one per supported Blender line; each has numpy<2 (Blender ships numpy 1.26), pyserial, onnxruntime,
# pytest and armnet (editable; the extras dev and blender of pyproject.toml). Never onnx or torch there: they break `import bpy`.
BPY_PY ?= python3.11
BPY_VERSIONS := 45 50
BPY_SPEC_45 := bpy==4.5.*
BPY_SPEC_50 := bpy==5.0.*
BPY_VENVS := $(foreach v,$(BPY_VERSIONS),$(VENV)-bpy$(v))

.PHONY: bpy-envs extension test-blender demo-blender

bpy-envs: $(foreach v,$(BPY_VENVS),$(v)/.installed)
$(VENV)-bpy%/.installed: pyproject.toml
	$(BPY_PY) -m venv $(VENV)-bpy$*
	$(VENV)-bpy$*/bin/pip install -q "$(BPY_SPEC_$*)" -e '.[dev,blender]'
	$(VENV)-bpy$*/bin/python -c "import bpy, numpy, onnxruntime, serial; print('bpy', bpy.app.version_string, 'numpy', numpy.__version__)"
	touch $@

# dist/armnet-<version>-<platform>.zip for every platform, validated by Blender's own extension validator.
extension: bpy-envs
	$(VENV)-bpy45/bin/python tools/build_extension.py

# The Blender tests install the linux-x64 zip into a throwaway Blender user folder under each Blender.
test-blender: extension
	@for v in $(BPY_VENVS); do echo "# tests/blender under $$v"; $$v/bin/python -P -m pytest -q tests/blender || exit 1; done

# The Blender half of the main job (the lead's `demo` calls this script): writes out/demo.blend.
demo-blender: extension
	$(VENV)-bpy45/bin/python -P tools/demo_blender.py --out out --no-build
