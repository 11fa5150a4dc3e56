"""The ``armnet`` subcommands, one module each (``add_arguments(parser)``, ``run(args) -> int``), and the motion
sources that feed the emulator. :mod:`armnet.fastrak` is the device leaf and imports nothing from here."""
