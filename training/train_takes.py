"""``python -m training train --takes DIR``: train a model on takes, or personalise one (``--from-model``).

The same path as training on mocap (:mod:`training.pipeline`): takes -> cleaned arms (:mod:`training.takes_data`,
thesis set names through :class:`armnet.take_sets.TakeCollection`) -> patterns -> a model kind trained with early
stopping -> ONNX with metadata (which users, tasks, sessions, takes and frames it saw, and the cleaning report);
or, with ``--from-model``, :func:`training.personalise.personalise`. A curves PNG is written beside the model.

``--progress-json`` prints one JSON object per line on stdout: ``{"event": "data", ...}``, ``{"event": "epoch",
"epoch": k, "max_epochs": n, "train": loss, "val": loss}`` and finally ``{"event": "done", "model": path, ...}``
(``{"event": "error", "message": ...}`` on failure): what the Blender add-on's Train step reads.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


WARN_FORGETTING_CM = 1.0  # the guard's increase above which the command warns


class Events:
    """JSON-lines progress on stdout (when enabled); human-readable lines on stderr otherwise."""

    def __init__(self, enabled: bool):
        self.enabled = enabled

    def __call__(self, event: str, **fields) -> None:
        if self.enabled:
            print(json.dumps(dict(fields, event=event), default=str), flush=True)

    def epoch_callback(self, max_epochs: int, stage: str = "train"):
        def on_epoch(epoch, hist):
            self("epoch", stage=stage, epoch=epoch + 1, max_epochs=max_epochs, train=hist.train[-1],
                 val=hist.val[-1], best_epoch=hist.best_epoch + 1)
        return on_epoch


def run_train_takes(args) -> int:
    events = Events(getattr(args, "progress_json", False))
    try:
        return _run(args, events)
    except (ValueError, OSError) as exc:  # TakeError, ModelFileError are ValueErrors
        events("error", message=str(exc))
        raise SystemExit(f"training: {exc}") from None


def _run(args, events: Events) -> int:
    from training import pipeline
    from training.takes_data import load_take_data
    from training.train import plot_curves

    progress = not events.enabled
    calibration_for = None
    if getattr(args, "calibrate_upper_arm", False):
        from armnet.body import calibrate_upper_arm_offsets

        def calibration_for(take):
            cal = take.calibration()
            return calibrate_upper_arm_offsets(take.sensor_track(sorted(cal.stations)).stations, cal)
    td = load_take_data(args.takes, tuple(args.select), session=args.session, progress=progress,
                        calibration_for=calibration_for)
    summary = td.summary(Path(args.takes).name)
    events("data", **{k: summary[k] for k in ("users", "tasks", "sessions", "frames", "seconds", "cleaning")},
           takes=len(td.takes))
    print(f"takes: {len(td.takes)} ({', '.join(td.takes)}); users {', '.join(td.users)}; tasks {', '.join(td.tasks)}; "
          f"sessions {', '.join(map(str, td.sessions))}; {td.frames} arm frames; cleaning {td.cleaning.as_dict()}",
          file=sys.stderr)
    out = Path(args.out)
    if args.from_model is not None:
        from training.personalise import PersonaliseConfig, personalise

        cfg = PersonaliseConfig(seed=args.seed, anchor=args.anchor, adapt=getattr(args, "adapt", "all"),
                                **{k: v for k, v in (("lr", args.lr), ("max_epochs", args.epochs),
                                                     ("val_share", args.val_share)) if v is not None})
        model = None if args.from_model == "default" else args.from_model
        report = personalise(model, td.arms, out, cfg=cfg, data_summary=summary, mocap=args.mocap,
                             progress=progress, on_epoch=events.epoch_callback(cfg.max_epochs, "personalise"))
        from training.train import History

        guard = report["errors"]["forgetting_guard"]
        if guard["increase_cm"] > WARN_FORGETTING_CM:
            print(f"warning: the personalised model is {guard['increase_cm']:.2f} cm worse on the original model's "
                  f"own validation data ({guard['data']}); check the takes' calibration, or try --anchor",
                  file=sys.stderr)
        hist = History(**report["history"])
        plot_curves(hist, out.with_suffix(".curves.png"), f"personalised {report['name']}")
        result = {"model": str(out), "name": report["name"], "errors": report["errors"],
                  "fine_tune": report["training"]["fine_tune"], "seconds": report["seconds"], "data": summary}
    else:
        config = {"max_epochs": args.epochs} if args.epochs else {}
        if args.lr:
            config["lr"] = args.lr
        kind = pipeline.get_kind(args.kind, tuple(args.hidden) if args.hidden else None, **config)
        net, hist, tsum = pipeline.train_kind(
            kind, td.arms, seed=args.seed, val_share=args.val_share or 0.1, progress=progress,
            augment={"proportions": args.aug_proportions, "noise": args.aug_noise},
            on_epoch=events.epoch_callback(kind.config.max_epochs))
        training = dict(tsum, kind=args.kind, description=kind.description, data=summary, users=td.users,
                        tasks=td.tasks, sessions=td.sessions, frames=td.frames, cleaning=td.cleaning.as_dict(),
                        command="python -m training train --takes <dir>"
                        + "".join(f" --select {s}" for s in args.select))
        pipeline.export_kind(net, kind, out, out.stem, td.arms, training)
        plot_curves(hist, out.with_suffix(".curves.png"), f"{args.kind} {tsum['shape']} on takes")
        result = {"model": str(out), "name": out.stem, "training": tsum, "data": summary}
    events("done", **result)
    if not events.enabled:
        print(json.dumps(result, indent=1, default=str))
    return 0
