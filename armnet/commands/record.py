"""``armnet record``: record a take from a FASTRAK or the emulator, without Blender.

``--seconds`` counts on the records' own clock, from the first record: the host's clock for a real device (or the
emulator on a pty), the device's clock for an in-process emulator (``--port "fastrak://?stations=4"``). So a
``--seconds 5`` take holds 5 s of device output however busy the machine is: with four stations, 150 records of
each (30 Hz). The in-process device keeps to the wall clock when it can and waits for the host when it cannot, so
the take may take a little longer than 5 s to record; it never loses records to load.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from armnet.fastrak.reader import FastrakReader
from armnet.takes import RecordWindow

DEFAULT_PARTS = ("torso", "head", "right_hand", "left_hand")  # stations 1..4 (armnet.virtual_sensors)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", required=True, help="serial device or pyserial URL (e.g. /dev/ttyUSB0, the link "
                        "`armnet emulate` prints, or fastrak://?stations=4&motion=rot for an in-process emulator)")
    parser.add_argument("--out", required=True, help="take directory to create, NAME.take (NAME = user-task-run)")
    parser.add_argument("--name", help="take name <user>-<task>-<run> (default: from --out)")
    parser.add_argument("--seconds", type=float, help="stop after this many seconds of records, on the device's "
                        "clock for a fastrak:// emulator (default: Ctrl-C)")
    parser.add_argument("--baud", type=int, default=115200)
    parser.add_argument("--mode", choices=("continuous", "polled"), default="continuous")
    parser.add_argument("--format", choices=("ascii", "binary"), default="binary")
    parser.add_argument("--units", choices=("inches", "cm"), default="cm")
    parser.add_argument("--items", default="2,4,11,16,1", help="output list for every station (default 2,4,11,16,1)")
    parser.add_argument("--hemisphere", default=None, help="hemisphere vector x,y,z, e.g. 1,0,0 (default: device's)")
    parser.add_argument("--parts", default=",".join(DEFAULT_PARTS),
                        help="body part of station 1,2,3,4 (default torso,head,right_hand,left_hand); a training "
                             "session trades one for an upper arm, e.g. torso,head,right_hand,right_upper_arm")
    parser.add_argument("--reset", action="store_true", help="send ^Y and wait out the self-test first")
    parser.add_argument("--reset-wait-s", type=float, default=10.0)
    parser.add_argument("--connect-timeout-s", type=float, default=10.0,
                        help="give up if no FASTRAK answers within this long (after any reset wait)")
    parser.add_argument("--notes", default="")
    parser.add_argument("--calibration", help="calibration JSON (the add-on's saved user file, or a bare calibration) "
                                               "stored in the take; without one the take bakes with the scene's")
    parser.add_argument("--upright", action="store_true",
                        help="sit-upright initialisation from the take's first second (needs --calibration): the "
                             "torso correction and stage anchor")


def _floats(text: str | None, n: int, what: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"{what} {text!r}: expected {n} comma-separated numbers") from None
    if len(values) != n:
        raise ValueError(f"{what} {text!r}: expected {n} numbers")
    return values


def run(args: argparse.Namespace) -> int:
    from armnet.takes import TakeLabels, TakeWriter

    out = Path(args.out)
    labels = TakeLabels.from_name(args.name or out.name, notes=args.notes)
    items = tuple(int(x) for x in args.items.split(","))
    from .motion_source import check_parts

    parts = list(check_parts(args.parts))
    from armnet.take_calibration import UPRIGHT_S, load_calibration_file, upright_from_records

    if args.upright and not args.calibration:
        raise ValueError("--upright needs --calibration (the user's measurements and sensor offsets)")
    calibration = load_calibration_file(args.calibration) if args.calibration else None
    reader = FastrakReader(args.port, baud=args.baud, mode=args.mode, items=items, units=args.units,
                           binary=args.format == "binary", hemisphere=_floats(args.hemisphere, 3, "--hemisphere"),
                           reset_first=args.reset, reset_wait_s=args.reset_wait_s)
    try:
        setup = _wait_for_setup(reader, timeout_s=(args.reset_wait_s if args.reset else 0.0) + args.connect_timeout_s)
        stations = {s: parts[s - 1] if s <= len(parts) else f"station{s}" for s in setup.stations}
        if calibration is not None:
            stations = {s: calibration.stations.get(s, p) for s, p in stations.items()}
        first, anchor = [], None
        if args.upright and calibration is not None:  # the header is written before any sample: hold 1 s back
            end = time.monotonic() + UPRIGHT_S
            while time.monotonic() < end:
                time.sleep(0.05)
                first += reader.drain_records()
            assert calibration is not None  # --upright needs --calibration (checked above)
            calibration, anchor = upright_from_records(calibration, first, args.units)
        writer = TakeWriter(out, labels=labels, stations=stations, units=args.units,
                            output_list={s: list(items) for s in setup.stations}, source=f"fastrak:{args.port}",
                            calibration=calibration, stage_anchor=anchor)
        writer.append(first)
        print(f"recording {labels.name} from {args.port}: stations {setup.stations}; Ctrl-C stops", file=sys.stderr)
        try:
            window = RecordWindow(args.seconds)
            last_report = time.monotonic()
            while not window.done:
                time.sleep(0.1)
                writer.append(window.keep(reader.drain_records()))
                if time.monotonic() - last_report >= 5.0:
                    s = reader.stats
                    print(f"  {writer.rows_written} records, {s.rate_hz:.1f} frames/s, {s.damaged} damaged"
                          + (f", last error: {s.last_error}" if s.last_error else ""), file=sys.stderr)
                    last_report = time.monotonic()
        except KeyboardInterrupt:
            pass
        finally:
            reader.close()
            writer.append(window.keep(reader.drain_records()))
            writer.close()
        s = reader.stats
        print(f"wrote {writer.rows_written} records to {out} ({s.reconnects} reconnects, {s.damaged} damaged bytes)",
              file=sys.stderr)
    finally:
        reader.close()
    return 0


def _wait_for_setup(reader: FastrakReader, timeout_s: float):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if reader.setup is not None:
            return reader.setup
        if reader.fatal_error:
            raise ValueError(reader.fatal_error)
        time.sleep(0.05)
    raise OSError(f"no FASTRAK answered on {reader.port}: {reader.stats.last_error or 'no reply'}")
