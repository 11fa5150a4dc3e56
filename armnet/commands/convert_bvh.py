"""``armnet convert-bvh``: BVH files -> takes, through virtual sensors (``armnet.virtual_sensors``).

Each BVH file becomes one take named from its file name (``armnet.mocap.labels_from_name``), e.g.
``dataset-2_wave-left-hand_normal_003.bvh`` -> ``bandai2B-wave.left.hand.normal-3.take``. The take holds the
sensor records (cm, degrees, quaternions) with the calibration that interprets them; ``extra`` keeps the source
file, rig, the kept BVH frame numbers' range and the transmitter pose in the BVH world (metres).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from armnet import takes
from armnet.mocap import labels_from_name, load_bvh_body_motion
from armnet.progress import progress
from armnet.spine import frames_anchor, frames_from_track
from armnet.virtual_sensors import Imperfections, VirtualCapture, sensor_track

ARMS = {
    "right": ("torso", "head", "right_hand", "right_upper_arm"),
    "left": ("torso", "head", "left_hand", "left_upper_arm"),
    "both": ("torso", "head", "right_hand", "left_hand", "right_upper_arm", "left_upper_arm"),
}


def take_labels(path: str | Path) -> takes.TakeLabels:
    """Thesis-style take labels from a BVH file name."""
    lab = labels_from_name(path)
    user, task, run = lab.take_name.rsplit("-", 2)
    return takes.TakeLabels(user, task, int(run), notes=f"from {Path(path).name}")


def write_take(path: Path, cap: VirtualCapture, labels: takes.TakeLabels, extra: dict) -> Path:
    """Write ``cap`` as a take (``armnet.takes.write_take_from_track``: cm, degrees, quaternions) with the stage
    anchor of its frames (``armnet.spine.frames_anchor``: the first frame's torso), as a recorded take has."""
    anchor = frames_anchor(frames_from_track(cap.track), cap.calibration)
    return Path(takes.write_take_from_track(path, cap.track, cap.calibration, labels, source="armnet convert-bvh",
                                            extra=extra, stage_anchor=anchor))


def convert(bvh: str | Path, out: str | Path, *, arm: str = "both", imperfect: bool = True, seed: int = 0,
            rig=None, rate_hz: float | None = None) -> Path:
    """Convert one BVH file to a take at ``out`` (a ``.take`` path, or a folder for ``<name>.take``)."""
    motion = load_bvh_body_motion(bvh, rig)
    imp = Imperfections(rate_hz=rate_hz) if imperfect else Imperfections.none()
    if rate_hz and not imperfect:
        imp.resample, imp.rate_hz = True, rate_hz
    parts = ARMS[arm]
    # one arm fits a real FASTRAK's four stations: torso 1, head 2, hand 3, upper arm 4
    stations = {i + 1: p for i, p in enumerate(parts)} if len(parts) <= 4 else None
    cap = sensor_track(motion, imperfections=imp, seed=seed, parts=parts, stations=stations)
    labels = take_labels(bvh)
    out = Path(out)
    path = out if out.suffix == takes.TAKE_SUFFIX else out / f"{labels.name}{takes.TAKE_SUFFIX}"
    extra = {
        "bvh": Path(bvh).name, "rig": motion.meta["rig"], "mocap_labels": motion.meta["labels"],
        "bvh_frames": [int(motion.meta["frames"][0]), int(motion.meta["frames"][-1])],
        "imperfect": bool(imperfect), "seed": int(seed),
        "transmitter_in_bvh_world_m": {"pos": cap.transmitter.pos[0].tolist(), "rot": cap.transmitter.rot[0].tolist()},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    return Path(write_take(path, cap, labels, extra))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bvh", nargs="+", help="BVH file(s)")
    parser.add_argument("--out", required=True, help="take path (NAME.take, one BVH) or folder for NAME.take")
    parser.add_argument("--arm", choices=sorted(ARMS), default="both",
                        help="sensors: torso, head, hand and upper arm of one arm on stations 1-4, or "
                        "'both' (default): both hands 3-4 and upper arms 5-6")
    parser.add_argument("--perfect", action="store_true", help="no FASTRAK imperfections, the BVH's own frames")
    parser.add_argument("--seed", type=int, default=0, help="seed of the imperfections (default 0)")
    parser.add_argument("--rate-hz", type=float, default=None, help="sampling rate (default 120 Hz / stations)")
    parser.add_argument("--rig", default=None, help="naming convention (daz, mixamo, ...) or rig mapping JSON (default: detected)")


def run(args: argparse.Namespace) -> int:
    if len(args.bvh) > 1 and Path(args.out).suffix == takes.TAKE_SUFFIX:
        raise ValueError("several BVH files need --out to be a folder")
    files = list(args.bvh)
    for i, bvh in enumerate(progress(files, label="convert-bvh") if len(files) > 1 else files):
        path = convert(bvh, args.out, arm=args.arm, imperfect=not args.perfect, seed=args.seed + i,
                       rig=args.rig, rate_hz=args.rate_hz)
        print(path)
    return 0

