"""The Blender benchmarks' one preamble: re-run the calling script in a bpy venv when this interpreter has no bpy
(``ARMNET_BPY_PYTHON``, else ``.venv-bpy45/bin/python`` beside the repository), then put the test helpers on the
path so that ``blender_ext_session`` can be imported before ``bpy``."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib.util import find_spec
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def ensure_bpy(script: str) -> None:
    """Exit with the bpy venv's run of ``script`` when bpy is missing here; otherwise return, paths set."""
    if find_spec("bpy") is None:
        py = Path(os.environ.get("ARMNET_BPY_PYTHON", ROOT / ".venv-bpy45" / "bin" / "python"))
        name = Path(script).stem
        if not py.exists():
            print(f"{name}: no bpy venv (run `make bpy-envs`)", file=sys.stderr)
            sys.exit(1)
        sys.exit(subprocess.call([str(py), "-P", script, *sys.argv[1:]]))
    sys.path.insert(0, str(ROOT / "tools"))
    sys.path.insert(0, str(ROOT / "tests" / "blender"))
