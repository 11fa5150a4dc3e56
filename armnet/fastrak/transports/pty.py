"""The pseudo-terminal transport: a :class:`~armnet.fastrak.device_model.FastrakDevice` on a pty that any host
opens as a serial port (VRPN, Vrui, pyserial...), on the wall clock, on one thread. POSIX only.

The host opens :attr:`PtyTransport.path`: a symlink to the current pty (``/dev/pts/N``, also
:attr:`PtyTransport.device`) that stays valid when a pulled cable (the ``cable`` fault) is plugged back in on a
new pty. The bytes are exactly the device model's.
"""

from __future__ import annotations

import os
import select
import shutil
import tempfile
import threading
import time

from ..device_model import FastrakDevice


class PtyTransport:
    """Carries ``device``'s bytes over a pty. ``link``: the symlink kept pointing at the current pty (default:
    one in a private temporary directory)."""

    def __init__(self, device: FastrakDevice, link: str | None = None) -> None:
        if link is not None and os.path.lexists(link) and not os.path.islink(link):
            raise ValueError(f"--link {link} exists and is not a symlink; not replacing it")
        self.dev = device
        self.link = link  # None: made in a private temporary directory by start()
        self._link_dir: str | None = None
        self.device = ""  # the bare pty, e.g. /dev/pts/7 (changes at every replug)
        self.path = ""
        self._master = self._slave = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> str:
        """Open the pty, power the device on, start the thread; returns the path a host should open."""
        if self.link is None:
            self._link_dir = tempfile.mkdtemp(prefix="armnet-fastrak-")
            self.link = os.path.join(self._link_dir, "tty")
        self._open_pty()
        self.dev.power_on(time.monotonic())
        self._thread = threading.Thread(target=self._run, name="fastrak-emulator", daemon=True)
        self._thread.start()
        return self.path

    def stop(self) -> None:
        self._stop.set()
        self._remove_link()  # first, as for a pulled cable: no host may reopen a pty number about to be reused
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_pty()
        self._remove_link()  # again, in case a replug raced with the stop
        if self._link_dir is not None:
            shutil.rmtree(self._link_dir, ignore_errors=True)
            self._link_dir = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def _open_pty(self) -> None:
        import tty

        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing before the host configures the port
        os.set_blocking(self._master, False)
        self.device = os.ttyname(self._slave)
        assert self.link is not None
        tmp = f"{self.link}.{os.getpid()}.tmp"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(self.device, tmp)
        os.replace(tmp, self.link)  # atomic: a host never sees the link missing or half made
        self.path = self.link

    def _remove_link(self) -> None:
        try:
            if self.link and os.path.islink(self.link):
                os.unlink(self.link)
        except FileNotFoundError:
            pass

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1

    def _run(self) -> None:
        dev = self.dev
        while not self._stop.is_set():
            now = time.monotonic()
            dev.advance(now)
            if not dev.plugged(now):
                if self._master >= 0:  # the port vanishes first: no host reopens a pty number another may get
                    self._remove_link()
                    self._close_pty()
                self._stop.wait(min(0.01, max(0.0, (dev.unplugged_until or now) - now)))
                continue
            if self._master < 0:  # plugged back in
                self._open_pty()
            wait = max(0.0, min(dev.next_cycle_at - time.monotonic(), 0.05))
            try:
                out = dev.output_waiting > 0
                readable, writable, _ = select.select([self._master], [self._master] if out else [], [], wait)
                if readable:
                    dev.receive(os.read(self._master, 4096), time.monotonic())
                if dev.output_waiting and (writable or not readable):
                    self._flush()
            except (BlockingIOError, InterruptedError):
                pass
            except OSError:  # the host side vanished in a way a pty reports as an error; keep the device alive
                self._stop.wait(0.01)

    def _flush(self) -> None:
        data = self.dev.take_output()
        try:
            n = os.write(self._master, data)
        except BlockingIOError:
            n = 0
        if n < len(data):
            self.dev.unsend(data[n:])
