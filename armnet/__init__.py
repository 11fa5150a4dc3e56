"""ArmNet core: FASTRAK driver and emulator, body model and IK, takes, BVH import, ONNX inference.

Pure numpy/pyserial/onnxruntime; never imports ``bpy``. Metres and radians inside (see docs/design.md).
"""

__version__ = "0.1.0"
