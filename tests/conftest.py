"""Collection rules shared by the whole suite.

The suite runs in three kinds of environment (see the Makefile): the training environment (numpy 2, PyTorch),
and the Blender environments (bpy with numpy 1.26, no PyTorch). Core tests run in both numpy lines; tests that
need PyTorch are only collected where it is installed, and the Blender tests only where bpy is.
"""

import importlib.util

collect_ignore = []
if importlib.util.find_spec("torch") is None:
    collect_ignore += ["test_training.py", "test_model.py", "test_experiments.py", "test_accuracy_tools.py",
                       "test_train_takes.py", "test_lag_nets.py", "test_regularisation.py",
                       "test_context_inputs.py", "test_learning_curve.py", "test_ceiling_split.py",
                       "test_calibration_study.py"]
if importlib.util.find_spec("bpy") is None:
    collect_ignore += ["blender"]

import pytest  # noqa: E402

#: test modules whose every test must leave no thread, pty or serial handle behind (conftest_fastrak.no_leaks)
LEAK_CHECKED = ("test_fastrak_", "test_cli")


@pytest.fixture(autouse=True)
def _no_leaked_threads_ptys_or_ports(request):
    name = request.node.path.name if hasattr(request.node, "path") else ""
    if not name.startswith(LEAK_CHECKED):
        yield
        return
    from conftest_fastrak import no_leaks

    with no_leaks():
        yield
