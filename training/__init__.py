"""ArmNet training: takes/motion -> patterns -> PyTorch -> ONNX with armnet metadata. Imports armnet; nothing
imports training. Entry point: ``python -m training`` (see docs/training.md)."""
