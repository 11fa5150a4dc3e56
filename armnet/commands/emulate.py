"""``armnet emulate``: a virtual FASTRAK on a pseudo-terminal until Ctrl-C (or ``--seconds``).

Prints exactly one line on stdout: the path a host should open, a symlink kept pointing at the current pty so it
survives an emulated cable pull (``--link``, default :func:`default_link`); the bare pty (``/dev/pts/N``, which
changes at a replug) and the progress go to stderr. For an emulator inside armnet's own process on any OS, open
``fastrak://?stations=4`` instead (:mod:`armnet.fastrak.transports.url`).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import time

from armnet.fastrak.emulator import Emulator, pty_available
from armnet.fastrak.faults import FAULT_KINDS, parse_faults

from .motion_source import load_motion


def default_link() -> str:
    """``<tmp>/armnet-fastrak-<user id>``: one predictable path per user (e.g. ``/tmp/armnet-fastrak-1000``)."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return os.path.join(tempfile.gettempdir(), f"armnet-fastrak-{uid}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--motion", help="a .take directory, a .bvh file, or a task: rand, rot, highrot "
                                         "(default: rand, procedural; rot/highrot press the stylus while grasping), "
                                         "or wrist_pivot (the right hand's wrist pivot, for armnet pivot)")
    parser.add_argument("--parts", default=None,
                        help="body part of station 1,2,3,4 (default torso,head,right_hand,left_hand); a training "
                             "session: e.g. torso,head,right_hand,right_upper_arm (upper arm from the ground truth)")
    parser.add_argument("--stations", type=int, default=4, choices=(1, 2, 3, 4),
                        help="receivers connected (stations 1..N; default 4)")
    parser.add_argument("--format", choices=("ascii", "binary"), default="ascii",
                        help="output format at power-up (hosts switch it with F/f; default ascii)")
    parser.add_argument("--units", choices=("inches", "cm"), default="inches", help="units at power-up")
    parser.add_argument("--faults", default="", help="fault schedule kind@seconds[:arg],... kinds: "
                                                     + ", ".join(FAULT_KINDS))
    parser.add_argument("--baud", type=int, default=115200, help="line rate that limits throughput (default 115200)")
    parser.add_argument("--busy-s", type=float, default=10.0, help="^Y self-test time in seconds (default 10)")
    parser.add_argument("--power-on", action="store_true",
                        help="start in the power-up self-test (silent for --busy-s seconds)")
    parser.add_argument("--link", help="the symlink to keep pointing at the pty, printed on stdout (survives a "
                                       "replug; default <tmp>/armnet-fastrak-<uid>)")
    parser.add_argument("--seconds", type=float, help="stop after this many seconds")
    parser.add_argument("--seed", type=int, default=0)


def _stop_on_sigterm(signum, frame) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    if not pty_available():
        raise ValueError("this OS has no pseudo-terminals for other programs to open; armnet's own driver reaches "
                         'an emulated FASTRAK in process: armnet record --port "fastrak://?stations=4"')
    link = args.link or default_link()
    if args.link is None and os.path.exists(link):
        raise ValueError(f"{link} points at a live pty (another `armnet emulate`?); stop it, remove the link, "
                         "or pass --link")
    track = load_motion(args.motion, seed=args.seed, **({"parts": args.parts} if args.parts else {}))
    missing = [s for s in range(1, args.stations + 1) if s not in track.stations]
    if missing:
        raise ValueError(f"the motion has no station(s) {missing}")
    emu = Emulator(track, connected=range(1, args.stations + 1), baud=args.baud, busy_s=args.busy_s,
                   faults=parse_faults(args.faults), link=link, seed=args.seed, power_on_busy=args.power_on,
                   binary=args.format == "binary", centimetres=args.units == "cm", transport="pty")
    signal.signal(signal.SIGTERM, _stop_on_sigterm)  # so a terminated emulator still cleans up its link
    emu.start()
    print(emu.path, flush=True)
    print(f"FASTRAK emulator: {args.stations} station(s), {len(track)} samples, {args.baud} baud; Ctrl-C stops\n"
          f"  open {emu.path} (now the pty {emu.device}; the link follows it across a cable-pull fault)",
          file=sys.stderr, flush=True)
    try:
        end = time.monotonic() + args.seconds if args.seconds else float("inf")
        while time.monotonic() < end:
            time.sleep(min(0.2, max(0.0, end - time.monotonic())))
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
        s = emu.stats
        print(f"sent {s.records_sent} records, {s.commands} commands, {s.errors} command errors", file=sys.stderr)
    return 0
