"""The Train step: recorded takes -> ``python -m training train --takes ...`` in a separate Python -> the new model.

Blender's own Python never imports PyTorch: training runs in the Python set once in the add-on's preferences
(*Training Python*, or the ``ARMNET_TRAINING_PYTHON`` environment variable), an environment with ArmNet's
``training`` package installed. The job is a child process reporting JSON lines (``--progress-json``: data,
epoch, done, error) read by a thread; a timer shows them in the Record panel; *Cancel* ends that child; when it is
done the new model becomes the scene's model (and the live session's, if one runs).
"""

from __future__ import annotations

import json
import os
import subprocess
import threading
from dataclasses import dataclass, field
from pathlib import Path

import bpy

from . import session
from .session import SessionError

ENV_VAR = "ARMNET_TRAINING_PYTHON"
HOW_TO = ("no training environment: make one with PyTorch and ArmNet's training package (in a checkout: "
          "'make venv', then set Preferences > Add-ons > ArmNet > Training Python to <checkout>/.venv/bin/python, "
          "or set ARMNET_TRAINING_PYTHON)")


def training_python(context=None) -> str:
    """The training environment's Python (preferences, else ``ARMNET_TRAINING_PYTHON``); SessionError with how to
    make one when there is none or it lacks ``training``."""
    p = session.prefs(context)
    exe = bpy.path.abspath(p.training_python) if p is not None and p.training_python else os.environ.get(ENV_VAR, "")
    if not exe:
        raise SessionError(HOW_TO)
    if not Path(exe).is_file():
        raise SessionError(f"training Python {exe}: no such file; {HOW_TO}")
    try:
        probe = subprocess.run([exe, "-c", "import training, torch, armnet"], capture_output=True, text=True,
                               timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SessionError(f"training Python {exe} does not run: {exc}") from None
    if probe.returncode != 0:
        last = (probe.stderr.strip().splitlines() or ["?"])[-1]
        raise SessionError(f"training Python {exe} cannot import training/torch ({last}); {HOW_TO}")
    return exe


@dataclass
class TrainJob:
    """One training run in a child process; ``events`` are its JSON lines, newest last."""

    command: list[str]
    out: Path
    process: subprocess.Popen | None = None
    events: list[dict] = field(default_factory=list)
    stderr_tail: list[str] = field(default_factory=list)
    error: str = ""
    model: str = ""
    cancelled: bool = False
    loaded: bool = False

    def start(self) -> "TrainJob":
        self.process = subprocess.Popen(self.command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                        bufsize=1)
        threading.Thread(target=self._read_stdout, daemon=True, name="armnet-train-out").start()
        threading.Thread(target=self._read_stderr, daemon=True, name="armnet-train-err").start()
        return self

    def _read_stdout(self) -> None:
        for line in self.process.stdout:
            line = line.strip()
            if not line.startswith("{"):
                continue
            try:
                ev = json.loads(line)
            except json.JSONDecodeError:
                continue
            self.events.append(ev)
            if ev.get("event") == "done":
                self.model = str(ev.get("model", ""))
            elif ev.get("event") == "error":
                self.error = str(ev.get("message", "training failed"))

    def _read_stderr(self) -> None:
        for line in self.process.stderr:
            self.stderr_tail = (self.stderr_tail + [line.rstrip()])[-20:]

    @property
    def running(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def wait(self, timeout: float | None = None) -> int:
        return self.process.wait(timeout)

    def cancel(self) -> None:
        """End the child (this job's own process, by its handle)."""
        if self.running:
            self.cancelled = True
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()

    def finish_error(self) -> str:
        """Why the finished job failed ('' when it succeeded)."""
        if self.cancelled:
            return "training cancelled"
        if self.error:
            return self.error
        rc = self.process.returncode if self.process else None
        if rc != 0 or not self.model:
            tail = next((ln for ln in reversed(self.stderr_tail) if ln.strip()), "")
            return f"training exited with code {rc}" + (f": {tail}" if tail else "")
        return ""

    def status_line(self) -> str:
        if self.running:
            ep = next((e for e in reversed(self.events) if e.get("event") == "epoch"), None)
            if ep:
                return f"training: epoch {ep['epoch']}/{ep['max_epochs']}, validation {ep['val']:.2e}"
            data = next((e for e in self.events if e.get("event") == "data"), None)
            return f"training: {data['frames']} frames of {data['takes']} takes" if data else "training: reading takes"
        err = self.finish_error()
        return err or f"trained {Path(self.model).name}" + (" (loaded)" if self.loaded else "")


JOB: TrainJob | None = None


def build_command(python: str, context) -> tuple[list[str], Path]:
    s = context.scene.armnet
    folder = session.takes_dir(context)
    select = s.train_select.strip()
    user = (s.take_user.strip() or s.user.strip() or "user")
    if s.train_out:
        out = Path(bpy.path.abspath(s.train_out))
    else:
        out = folder / "models" / f"{user}-{select.replace(',', '_') or 'all'}.onnx"
    cmd = [python, "-m", "training", "train", "--takes", str(folder), "--out", str(out), "--progress-json"]
    if select:
        cmd += ["--select", select]
    if s.train_epochs:
        cmd += ["--epochs", str(int(s.train_epochs))]
    if s.train_personalise:
        model = bpy.path.abspath(s.model_path) if s.model_path and s.model_path != "heuristic" else ""
        cmd += ["--from-model"] + ([model] if model else [])
    return cmd, out


def start(context) -> TrainJob:
    """Start training on the takes folder (SessionError: no environment, a job already running)."""
    global JOB
    if JOB is not None and JOB.running:
        raise SessionError("a training job is already running (Cancel it first)")
    python = training_python(context)
    cmd, out = build_command(python, context)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        JOB = TrainJob(cmd, out).start()
    except OSError as exc:
        raise SessionError(f"cannot start training: {exc}") from None
    if not bpy.app.timers.is_registered(_poll_timer):
        bpy.app.timers.register(_poll_timer, first_interval=0.5)
    session.notify("INFO", f"Training started: {out.name}")
    return JOB


def poll(context=None) -> bool:
    """Once the job has ended: load its model (scene model path, live predictor) or report its error. Returns
    True while the job still runs. The timer calls it; tests may too."""
    job = JOB
    if job is None or job.loaded:
        return False
    if job.running:
        return True
    job.wait()
    err = job.finish_error()
    if err:
        job.loaded = True  # nothing more to do
        session.notify("ERROR", err)
        return False
    context = context or bpy.context
    try:
        label = session.swap_model(job.model)
    except SessionError as exc:
        job.error = str(exc)
        job.loaded = True
        session.notify("ERROR", f"trained model not loaded: {exc}")
        return False
    context.scene.armnet.model_path = job.model
    job.loaded = True
    session.notify("INFO", f"Trained model loaded: {label}")
    return False


def _poll_timer():
    try:
        again = poll()
    except Exception as exc:  # never let a timer raise
        session.notify("ERROR", f"training: {exc}")
        return None
    return 0.5 if again else None


def cancel() -> None:
    if JOB is not None:
        JOB.cancel()


class ARMNET_OT_train(bpy.types.Operator):
    """Train a model on the recorded takes (personalise the current model, or a new one) in the training Python
    set in the preferences; the new model is loaded when it is done"""
    bl_idname = "armnet.train"
    bl_label = "Train"

    def execute(self, context):
        from .ops import _guard

        ok, job = _guard(self, start, context)
        if not ok:
            return {'CANCELLED'}
        self.report({'INFO'}, f"Training {job.out.name}")
        return {'FINISHED'}


class ARMNET_OT_train_cancel(bpy.types.Operator):
    """Stop the running training job"""
    bl_idname = "armnet.train_cancel"
    bl_label = "Cancel Training"

    def execute(self, context):
        cancel()
        self.report({'INFO'}, "Training cancelled")
        return {'FINISHED'}


classes = (ARMNET_OT_train, ARMNET_OT_train_cancel)
_register, _unregister = bpy.utils.register_classes_factory(classes)


def register():
    _register()


def unregister():
    cancel()
    if bpy.app.timers.is_registered(_poll_timer):
        bpy.app.timers.unregister(_poll_timer)
    _unregister()
