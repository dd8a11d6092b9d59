"""Expose a simulated Nanomodem on a pseudo-terminal, so the firmware opens it like /dev/ttyUSB0.

The pty master is served from the event loop (``loop.add_reader``): bytes the firmware writes go to
the modem's ``write``; the modem's output is written back to the master. The bridge keeps its own
handle on the slave open, so the pty survives the firmware closing and reopening it.

The pty itself has no baud rate (its termios speed is ignored): the pacing is the modem's. Its
output comes out byte by byte at the modem's rate (1.0417 ms a byte at 9600 Bd) and is written to
the master as it comes, so the host reads it spaced as from a USB serial adapter. What the host
writes is handed to the modem as the OS delivers it, at the loop time it is read (wall time in
``--realtime``), and the modem puts it on its line one byte time apart behind what is already
there, as an adapter's FIFO does; the modem's ~2 ms command timeout is judged on those arrival
times.

Jitter: on a loaded machine a reply may be written to the master in bunches (the loop ran late
and releases every byte that is due at once), and a host's write could in principle reach the
master in pieces. No extra tolerance is added for the latter: a piece that comes while the line
is still sending the earlier ones (n x 1.04 ms for n bytes) joins it without a gap, exactly as on
an adapter; a loop that runs late reads what has come so far in one go, so its lag merges pieces
and never splits them; and a small write (a command is at most 71 bytes) goes through the Linux
pty in one piece. A piece more than ~2 ms after the line has emptied is a real gap, which the real
modem would refuse too; widening the rule here would hide a host that writes a command in pieces.
"""

import asyncio
import logging
import os
import tty
from collections.abc import Callable
from typing import Protocol

_log = logging.getLogger(__name__)

_READ_CHUNK_N = 4096


class ByteDevice(Protocol):
    """The in-process byte interface of a simulated serial device (SimNanomodem has it)."""

    def write(self, data: bytes) -> None: ...

    def read_available(self) -> bytes: ...

    def set_listener(self, listener: Callable[[], None] | None) -> None: ...


class PtyBridge:
    """A pty pair whose slave device path behaves like the modem's serial port."""

    def __init__(self, device: ByteDevice, loop: asyncio.AbstractEventLoop) -> None:
        self._device = device
        self._loop = loop
        self._master_fd, self._slave_fd = os.openpty()
        # Raw mode on the slave: no echo, no CR/LF translation, no line buffering (binary payloads).
        tty.setraw(self._slave_fd)
        os.set_blocking(self._master_fd, False)
        self.path: str = os.ttyname(self._slave_fd)
        """Slave device path, e.g. /dev/pts/7."""
        self._pending_out = bytearray()
        self._closed = False
        loop.add_reader(self._master_fd, self._on_readable)
        device.set_listener(self._on_device_output)

    def close(self) -> None:
        """Remove the pty; a firmware process that has it open sees its device vanish."""
        if self._closed:
            return
        self._closed = True
        self._device.set_listener(None)
        self._loop.remove_reader(self._master_fd)
        self._loop.remove_writer(self._master_fd)
        os.close(self._master_fd)
        os.close(self._slave_fd)

    def _on_readable(self) -> None:
        try:
            data = os.read(self._master_fd, _READ_CHUNK_N)
        except BlockingIOError:
            return
        except OSError as err:
            _log.warning("pty %s: read failed (%s); closing the bridge", self.path, err)
            self.close()
            return
        if data:
            self._device.write(data)

    def _on_device_output(self) -> None:
        if self._closed:
            return
        self._pending_out += self._device.read_available()
        self._flush()

    def _flush(self) -> None:
        try:
            written = os.write(self._master_fd, self._pending_out) if self._pending_out else 0
        except BlockingIOError:
            written = 0
        except OSError as err:
            dropped_n = len(self._pending_out)
            _log.warning("pty %s: write failed (%s); dropped %d bytes", self.path, err, dropped_n)
            self._pending_out.clear()
            return
        del self._pending_out[:written]
        # The firmware is not reading fast enough: finish when the master can take more.
        if self._pending_out:
            self._loop.add_writer(self._master_fd, self._flush)
        else:
            self._loop.remove_writer(self._master_fd)


def open_pty_modem(device: ByteDevice, loop: asyncio.AbstractEventLoop) -> PtyBridge:
    """Bridge ``device`` to a new pty; ``.path`` is the device to open, ``.close()`` removes it."""
    return PtyBridge(device, loop)
