"""The ``armnet`` command line: one subcommand per module, imported only when used.

Each module named in ``COMMANDS`` provides ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "emulate": ("armnet.commands.emulate", "run a virtual FASTRAK on a pseudo-terminal"),
    "record": ("armnet.commands.record", "record a take from a FASTRAK or the emulator"),
    "convert-bvh": ("armnet.commands.convert_bvh", "turn a BVH file into a take through virtual sensors"),
    "predict": ("armnet.commands.predict", "predict elbows for a BVH file and write them as CSV"),
    "pivot": ("armnet.commands.pivot", "the hand sensor's offset to the wrist from a wrist-pivot take"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="armnet", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    argv = sys.argv[1:] if argv is None else argv
    wanted = argv[0] if argv and not argv[0].startswith("-") else None
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        if name == wanted:
            module = importlib.import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (OSError, ValueError) as exc:  # clear one-line errors for bad input, no traceback
        print(f"armnet {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
