# ArmNet: `make demo` runs the main job, `make test` the whole suite. Each sets up what it needs.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
export ARMNET_MOCAP_DIR ?= $(abspath ../shared/mocap)
export ARMNET_MOCAP_EXTRA_DIR ?= $(abspath ../shared/mocap-extra)
export ARMNET_FASTRAK_CAPTURE ?= $(abspath ../shared/reference/fastrak_capture/real_ascii_capture.raw)
# the Blender Train step's training environment (tests/blender/test_training_loop.py)
export ARMNET_TRAINING_PYTHON ?= $(abspath $(BIN)/python)

.PHONY: venv lint test test-core test-core-np1 demo bench clean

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

# Lint and types on armnet/ (configured in pyproject.toml): ruff (pyflakes, import order, bugbear), then mypy.
lint: venv
	$(BIN)/ruff check armnet
	$(BIN)/mypy

test: lint test-core test-core-np1 test-blender

# The main job: build and install the extension into headless Blender 4.5, stream the emulated FASTRAK (built-in
# thesis task motion) through the real serial path with the shipped model, record a take, bake it, out/demo.blend.
demo: demo-blender

bench: venv extension
	@for f in benchmarks/bench_*.py; do echo "# $$f"; $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) $(VENV)-bpy* dist out

# --- Blender: bpy (Blender as a Python module) venvs, the extension zip(s), tests under each Blender ---
# The version matrix: the oldest release the manifest declares (4.2.0), the 4.5 LTS, 5.0, and the newest 5.x on
# Python 3.13. The development lines (45, 50) get numpy<2 (Blender ships 1.26), pyserial, onnxruntime, pytest
# and armnet (editable; the extras dev and blender of pyproject.toml): they build the zip and run the core tests
# on numpy 1.26. The edge lines (42, 53) are bpy and pytest only, like a user's Blender: everything else the
# add-on needs must come from the zip's wheels. Never onnx or torch in any of them: they break `import bpy`.
BPY_PY ?= python3.11
BPY_VERSIONS := 45 50
BPY_EDGE_VERSIONS := 42 53
BPY_SPEC_42 := bpy==4.2.0
BPY_SPEC_45 := bpy==4.5.*
BPY_SPEC_50 := bpy==5.0.*
BPY_SPEC_53 := bpy==5.3.*
BPY_EXTRA_42 := 'numpy<2'
BPY_PY_42 ?= $(BPY_PY)
BPY_PY_53 ?= env PYENV_VERSION=3.13.0 python3.13
BPY_VENVS := $(foreach v,$(BPY_VERSIONS),$(VENV)-bpy$(v))
BPY_EDGE_VENVS := $(foreach v,$(BPY_EDGE_VERSIONS),$(VENV)-bpy$(v))

.PHONY: bpy-envs bpy-edge-envs extension test-blender demo-blender

bpy-envs: $(foreach v,$(BPY_VENVS),$(v)/.installed)
bpy-edge-envs: $(foreach v,$(BPY_EDGE_VENVS),$(v)/.edge-installed)
$(VENV)-bpy%/.installed: pyproject.toml
	$(BPY_PY) -m venv $(VENV)-bpy$*
	$(VENV)-bpy$*/bin/pip install -q "$(BPY_SPEC_$*)" -e '.[dev,blender]'
	$(VENV)-bpy$*/bin/python -c "import bpy, numpy, onnxruntime, serial; print('bpy', bpy.app.version_string, 'numpy', numpy.__version__)"
	touch $@
$(VENV)-bpy%/.edge-installed:
	$(BPY_PY_$*) -m venv $(VENV)-bpy$*
	$(VENV)-bpy$*/bin/pip install -q "$(BPY_SPEC_$*)" 'pytest>=8' 'pytest-timeout>=2.3' $(BPY_EXTRA_$*)
	$(VENV)-bpy$*/bin/python -c "import bpy, numpy; print('bpy', bpy.app.version_string, 'numpy', numpy.__version__)"
	touch $@

# dist/armnet-<version>-<platform>.zip for every platform, validated by Blender's own extension validator.
extension: bpy-envs
	$(VENV)-bpy45/bin/python tools/build_extension.py

# The Blender tests install the linux-x64 zip into a throwaway Blender user folder under each Blender of the
# matrix (the same zip for all: it carries the Python 3.11 and 3.13 wheels): every test on the development lines,
# on the edge lines the smoke set (install and enable, Live with the shipped model, record, bake, undo, user data
# surviving an uninstall, the other platforms' zips loading), the rig matrix (every convention live and baked) and
# the rig pose tests (metarig, Rigify-generated rig).
# `make test-blender BPY_EDGE_TESTS=tests/blender` runs every test there too.
BPY_EDGE_TESTS ?= tests/blender/test_install.py tests/blender/test_undo.py tests/blender/test_user_data.py \
	tests/blender/test_platform_zips.py tests/blender/test_session_ui.py tests/blender/test_rig_matrix.py \
	tests/blender/test_rig_pose.py
test-blender: extension bpy-edge-envs
	@for v in $(BPY_VENVS); do echo "# tests/blender under $$v"; $$v/bin/python -P -m pytest -q tests/blender || exit 1; done
	@for v in $(BPY_EDGE_VENVS); do echo "# $(BPY_EDGE_TESTS) under $$v"; \
		$$v/bin/python -P -m pytest -q $(BPY_EDGE_TESTS) || exit 1; done

# The Blender half of the main job (the lead's `demo` calls this script): writes out/demo.blend.
demo-blender: extension
	$(VENV)-bpy45/bin/python -P tools/demo_blender.py --out out --no-build
