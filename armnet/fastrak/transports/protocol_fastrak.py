"""pyserial's entry point for ``fastrak://`` URLs (``serial.protocol_handler_packages``); see :mod:`.url`."""

from .url import FastrakSerial as Serial

__all__ = ["Serial"]
