"""Transports that carry the device model's bytes: :mod:`.pty` (a pseudo-terminal, POSIX) and :mod:`.url`
(pyserial's ``fastrak://`` URL handler, in process, any OS; its pyserial entry point is ``protocol_fastrak``)."""

from __future__ import annotations

import serial

PACKAGE = __name__


def register() -> None:
    """Let ``serial.serial_for_url`` open ``fastrak://`` URLs (idempotent)."""
    if PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(PACKAGE)


register()
