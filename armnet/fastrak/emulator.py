"""A virtual FASTRAK on a pseudo-terminal: the device model (:mod:`.device_model`) on the pty transport
(:mod:`.transports.pty`), as third-party hosts such as VRPN open it. For an in-process device on any OS use the
``fastrak://`` pyserial URL (:mod:`.transports.url`).

``Emulator(track, ...)`` takes the :class:`~.device_model.FastrakDevice` arguments plus ``link``;
``start() -> path``, ``stop()``, ``path``/``device`` (the stable link / the bare pty) and, from the device model,
``inject``, ``stats``, ``sent_log`` (device times on the monotonic clock), ``cfg``/``saved``/``factory``, ``baud``.
"""

from __future__ import annotations

from typing import Any

from .device_model import FastrakDevice
from .transports.pty import PtyTransport


class Emulator:
    """A :class:`FastrakDevice` carried over a :class:`PtyTransport` (see the module docstring)."""

    def __init__(self, track, *, link: str | None = None, **device_kwargs: Any) -> None:
        self.model = FastrakDevice(track, **device_kwargs)
        self.transport = PtyTransport(self.model, link)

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
    def link(self) -> str | None:
        return self.transport.link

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
