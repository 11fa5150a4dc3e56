"""A virtual FASTRAK: the device model (:mod:`.device_model`) on a transport: the pty (:mod:`.transports.pty`), as
third-party hosts such as VRPN open it, or, where no pty exists (Windows), the in-process ``fastrak://`` pyserial
URL (:mod:`.transports.url`) that armnet's own driver opens the same way.

``Emulator(track, ..., transport="auto"|"pty"|"url")`` takes the :class:`~.device_model.FastrakDevice` arguments
plus ``link`` (pty) and ``clock`` (url: the device clock, default real-time paced);
``start() -> path``, ``stop()``, ``path``/``device`` (the stable link / the bare pty) and, from the device model,
``inject``, ``stats``, ``sent_log`` (device times on the monotonic clock), ``cfg``/``saved``/``factory``, ``baud``.
"""

from __future__ import annotations

import os
from typing import Any

from .clock import WALL, Clock, DeviceClock
from .device_model import FastrakDevice
from .transports.pty import PtyTransport
from .transports.url import UrlTransport

TRANSPORTS = ("auto", "pty", "url")


def pty_available() -> bool:
    return os.name == "posix" and hasattr(os, "openpty")


class Emulator:
    """A :class:`FastrakDevice` carried over a :class:`PtyTransport` or a :class:`UrlTransport` (see the module
    docstring); ``path`` is what a host opens."""

    def __init__(self, track, *, link: str | None = None, transport: str = "auto", clock: DeviceClock | None = None,
                 **device_kwargs: Any) -> None:
        if transport not in TRANSPORTS:
            raise ValueError(f"transport must be one of {', '.join(TRANSPORTS)}, not {transport!r}")
        self.model = FastrakDevice(track, **device_kwargs)
        use_pty = transport == "pty" or (transport == "auto" and pty_available())
        self.transport: PtyTransport | UrlTransport = (PtyTransport(self.model, link) if use_pty
                                                       else UrlTransport(self.model, clock))

    def start(self) -> str:
        return self.transport.start()

    def stop(self) -> None:
        self.transport.stop()

    @property
    def path(self) -> str:
        return self.transport.path

    @property
    def device(self) -> str:
        return self.transport.device

    @property
    def clock(self) -> Clock:
        """The clock of the device's times (``sent_log``, faults): the wall clock's ``monotonic`` on a pty."""
        return self.transport.clock if isinstance(self.transport, UrlTransport) else WALL

    @property
    def link(self) -> str | None:
        return getattr(self.transport, "link", None)

    def __getattr__(self, name: str) -> Any:  # the device model's state: stats, sent_log, cfg, inject, ...
        if name in ("model", "transport"):
            raise AttributeError(name)
        return getattr(self.model, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name in ("model", "transport") or not hasattr(self, "model") or not hasattr(self.model, name):
            object.__setattr__(self, name, value)
        else:
            setattr(self.model, name, value)

    def __enter__(self) -> "Emulator":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
