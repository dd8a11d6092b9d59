"""Nanomodem v3 driver: asyncio commands over a serial port, one transmission at a time.

Part: Succorfish Nanomodem v3, NM3 firmware (hardware.md section 7 for the protocol, section 2 for
serial + asyncio). A reader thread around ``serial.Serial.read()`` hands bytes to the event loop
with ``call_soon_threadsafe`` (works with any pyserial URL and a pty); commands are written in one
``write()``. An in-process ByteStream is drained from loop callbacks instead, and read every 0.2 s
so that a vanished one is noticed with nothing written. When the device disappears, pending
commands fail with LinkError and the driver reopens it every ~1 s from a loop timer until it is
back. All timing uses the event loop's clock, so the driver also runs in a virtual-time loop
(there, prefer the in-process ByteStream port: a reader thread's bytes arrive in real time).
"""

import asyncio
import contextlib
import logging
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import serial  # type: ignore[import-untyped]  # pyserial ships no type hints

from zodiaq_fw.drivers.nanomodem_protocol import (
    PING_AIR_TIME_S,
    AddressSet,
    Error,
    LocalAck,
    Range,
    Received,
    Reply,
    ReplyParser,
    Status,
    Timeout,
    air_time_s,
    encode_broadcast,
    encode_ping,
    encode_set_address,
    encode_status_query,
    encode_unicast,
    encode_unicast_ack,
)
from zodiaq_fw.errors import LinkError

_log = logging.getLogger(__name__)

BAUD = 9600
ACK_TIMEOUT_S = 1.0
"""Local acknowledgement (``$...``, ``#A...``) of any command."""
RESULT_WINDOW_S = 4.0
"""The modem's own wait for a ping / ack answer before it prints ``#TO``."""
RESULT_MARGIN_S = 1.0
"""Slack on top of air time + window before we decide the modem itself has gone quiet."""
TX_GUARD_S = 0.05
"""Extra wait after a data packet's air time before the next command (serial and turnaround)."""
REOPEN_INTERVAL_S = 1.0
RECEIVED_QUEUE_N = 64
_READ_TIMEOUT_S = 0.2
_STREAM_POLL_S = 0.2
"""A ByteStream is read at least this often, s: a vanished device says so only when touched."""
_WRITE_TIMEOUT_S = 1.0


@dataclass(frozen=True)
class ModemStatus:
    """Own address and supply voltage, from ``$?``."""

    address: int
    supply_v: float
    version: str | None = None


class ByteStream(Protocol):
    """An in-process serial device (e.g. hw_sim's SimNanomodem): no thread, no file descriptor."""

    def write(self, data: bytes) -> None: ...

    def read_available(self) -> bytes: ...

    def set_listener(self, listener: Callable[[], None] | None) -> None: ...


class _Port(Protocol):
    def open(self) -> None: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class _SerialPort:
    """pyserial device plus its reader thread; the callbacks are already thread-safe wrappers."""

    def __init__(
        self,
        url: str,
        baudrate: int,
        on_bytes: Callable[[bytes], None],
        on_lost: Callable[[Exception], None],
    ) -> None:
        self._url = url
        self._baudrate = baudrate
        self._on_bytes = on_bytes
        self._on_lost = on_lost
        self._serial: serial.Serial | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def open(self) -> None:
        self._serial = serial.serial_for_url(
            self._url,
            baudrate=self._baudrate,
            timeout=_READ_TIMEOUT_S,
            write_timeout=_WRITE_TIMEOUT_S,
        )
        self._thread = threading.Thread(
            target=self._read_forever, name=f"nanomodem-rx {self._url}", daemon=True
        )
        self._thread.start()

    def write(self, data: bytes) -> None:
        assert self._serial is not None
        self._serial.write(data)

    def close(self) -> None:
        self._stop.set()
        if self._serial is None:
            return
        if self._thread is not None and self._thread is not threading.current_thread():
            # Some URL handlers lack cancel_read; then the read timeout ends the thread.
            with contextlib.suppress(serial.SerialException, OSError, AttributeError):
                self._serial.cancel_read()
            # Bounded: cancel_read (or the 0.2 s read timeout) makes the thread return promptly.
            self._thread.join(timeout=2 * _READ_TIMEOUT_S)
        try:
            self._serial.close()
        except (serial.SerialException, OSError) as err:
            _log.debug("closing %s: %s", self._url, err)

    def _read_forever(self) -> None:
        ser = self._serial
        assert ser is not None
        while not self._stop.is_set():
            try:
                data = ser.read(ser.in_waiting or 1)
            except Exception as err:  # noqa: BLE001 - thread boundary: any failure ends the link
                if not self._stop.is_set():
                    self._on_lost(err)
                return
            if data:
                self._on_bytes(data)


class _StreamPort:
    """A ByteStream; output is drained from a loop callback so the device never re-enters us.

    Besides each listener call it is drained every _STREAM_POLL_S, the stand-in for the serial
    reader thread's endless read: a vanished device calls no listener, it only fails when read.
    """

    def __init__(
        self,
        stream: ByteStream,
        loop: asyncio.AbstractEventLoop,
        on_bytes: Callable[[bytes], None],
        on_lost: Callable[[Exception], None],
    ) -> None:
        self._stream = stream
        self._loop = loop
        self._on_bytes = on_bytes
        self._on_lost = on_lost
        self._open = False
        self._poll: asyncio.TimerHandle | None = None

    def open(self) -> None:
        self._open = True
        self._stream.set_listener(self._schedule_drain)
        self._schedule_drain()
        self._poll = self._loop.call_later(_STREAM_POLL_S, self._poll_drain)

    def write(self, data: bytes) -> None:
        self._stream.write(data)

    def close(self) -> None:
        self._open = False
        if self._poll is not None:
            self._poll.cancel()
            self._poll = None
        self._stream.set_listener(None)

    def _schedule_drain(self) -> None:
        self._loop.call_soon(self._drain)

    def _poll_drain(self) -> None:
        self._drain()
        if self._open:
            self._poll = self._loop.call_later(_STREAM_POLL_S, self._poll_drain)

    def _drain(self) -> None:
        if not self._open:
            return
        try:
            data = self._stream.read_available()
        except (serial.SerialException, OSError) as err:
            # Runs as a loop callback: report the loss as the reader thread does, never raise.
            self._on_lost(err)
            return
        if data:
            self._on_bytes(data)


@dataclass
class _Waiter:
    command: bytes
    matches: Callable[[Reply], bool]
    future: "asyncio.Future[Reply]"
    takes_error: bool


class Nanomodem:
    """Acoustic modem on a serial device path / pyserial URL, or on an in-process ByteStream.

    Commands are serialised (one at a time, FIFO), and a transmission holds the modem until its
    packet is in the water (broadcast, unicast) or its answer is in (ping, acknowledged unicast).
    Every command raises LinkError when the link is down, the modem answers ``E``, or it stays
    silent past its timeout.
    """

    def __init__(
        self,
        port: str | ByteStream,
        *,
        baudrate: int = BAUD,
        reopen_interval_s: float = REOPEN_INTERVAL_S,
    ) -> None:
        self._port_spec = port
        self._name = port if isinstance(port, str) else type(port).__name__
        self._baudrate = baudrate
        self._reopen_interval_s = reopen_interval_s
        self._loop: asyncio.AbstractEventLoop | None = None
        self._port: _Port | None = None
        self._generation = 0
        self._parser = ReplyParser()
        self._waiters: list[_Waiter] = []
        self._lock = asyncio.Lock()
        self._received: asyncio.Queue[Received] = asyncio.Queue(maxsize=RECEIVED_QUEUE_N)
        self._up = asyncio.Event()
        self._closing = False
        self._down_logged = False
        self._timer: asyncio.TimerHandle | None = None

    # --- lifecycle --------------------------------------------------------------------------------

    @property
    def up(self) -> bool:
        """True while the serial device is open and usable."""
        return self._up.is_set()

    async def open(self) -> None:
        """Open the device. If it is missing, log once and keep retrying in the background."""
        self._loop = asyncio.get_running_loop()
        self._closing = False
        self._try_open()

    async def wait_up(self) -> None:
        """Return once the device is open (immediately if it is)."""
        await self._up.wait()

    async def close(self) -> None:
        """Close the device and stop reconnecting; pending commands fail with LinkError."""
        self._closing = True
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._shut_port(LinkError(f"Nanomodem on {self._name}: driver closed"))

    def received(self) -> "asyncio.Queue[Received]":
        """Payloads heard on the water, oldest first (the oldest is dropped when 64 wait)."""
        return self._received

    # --- commands ---------------------------------------------------------------------------------

    async def status(self) -> ModemStatus:
        """Own address and supply voltage (``$?``)."""
        async with self._lock:
            reply = await self._exchange(encode_status_query(), lambda r: isinstance(r, Status))
        assert isinstance(reply, Status)
        return ModemStatus(reply.addr, reply.volts, reply.version)

    async def set_address(self, addr: int) -> None:
        """Set the modem's own address (``$Axxx``)."""
        command = encode_set_address(addr)
        async with self._lock:
            await self._exchange(command, lambda r: r == AddressSet(addr))

    async def ping(self, addr: int) -> float | None:
        """One-way range to node ``addr``, m (at the firmware's 1500 m/s); None on ``#TO``."""
        command = encode_ping(addr)
        async with self._lock:
            return await self._ranged(command, LocalAck("P", f"{addr:03d}"), addr, PING_AIR_TIME_S)

    async def broadcast(self, payload: bytes) -> None:
        """Send 2..64 bytes to every node; returns once the packet has left the transducer."""
        command = encode_broadcast(payload)
        async with self._lock:
            await self._exchange(command, lambda r: r == LocalAck("B", f"{len(payload):02d}"))
            await asyncio.sleep(air_time_s(len(payload)) + TX_GUARD_S)

    async def unicast(self, addr: int, payload: bytes) -> None:
        """Send 2..64 bytes to node ``addr`` without acknowledgement."""
        command = encode_unicast(addr, payload)
        fields = f"{addr:03d}{len(payload):02d}"
        async with self._lock:
            await self._exchange(command, lambda r: r == LocalAck("U", fields))
            await asyncio.sleep(air_time_s(len(payload)) + TX_GUARD_S)

    async def unicast_ack(self, addr: int, payload: bytes) -> float | None:
        """Send 2..64 bytes to node ``addr``; its range in m once acknowledged, None on ``#TO``."""
        command = encode_unicast_ack(addr, payload)
        ack = LocalAck("M", f"{addr:03d}{len(payload):02d}")
        async with self._lock:
            return await self._ranged(command, ack, addr, air_time_s(len(payload)))

    async def raw_command(self, command: bytes, timeout_s: float = ACK_TIMEOUT_S) -> Reply:
        """Write raw bytes; return the first reply that is not a received packet (``E`` included).

        For consoles and diagnostics: it does not wait out air time, so a transmission started
        this way can make the next command meet a busy modem.
        """
        async with self._lock:
            return await self._exchange(
                command, lambda r: not isinstance(r, Received), timeout_s, takes_error=False
            )

    async def _ranged(
        self, command: bytes, ack: LocalAck, addr: int, own_air_time_s: float
    ) -> float | None:
        result = self._expect(
            command, lambda r: r == Timeout() or (isinstance(r, Range) and r.addr == addr), False
        )
        try:
            await self._exchange(command, lambda r: r == ack)
            reply = await self._await(
                result, own_air_time_s + RESULT_WINDOW_S + RESULT_MARGIN_S, "ping/ack result"
            )
        finally:
            self._forget(result)
        return reply.range_m if isinstance(reply, Range) else None

    # --- plumbing ---------------------------------------------------------------------------------

    async def _exchange(
        self,
        command: bytes,
        matches: Callable[[Reply], bool],
        timeout_s: float = ACK_TIMEOUT_S,
        *,
        takes_error: bool = True,
    ) -> Reply:
        """Write one command and wait for the reply ``matches`` accepts; caller holds the lock."""
        waiter = self._expect(command, matches, takes_error)
        try:
            self._write(command)
            return await self._await(waiter, timeout_s, "answer")
        finally:
            self._forget(waiter)

    def _expect(
        self, command: bytes, matches: Callable[[Reply], bool], takes_error: bool
    ) -> _Waiter:
        if not self.up or self._loop is None:
            raise LinkError(f"Nanomodem on {self._name}: link down")
        waiter = _Waiter(command, matches, self._loop.create_future(), takes_error)
        self._waiters.append(waiter)
        return waiter

    def _forget(self, waiter: _Waiter) -> None:
        if waiter in self._waiters:
            self._waiters.remove(waiter)
        if not waiter.future.done():
            waiter.future.cancel()
        elif not waiter.future.cancelled():
            # A link loss fails every waiter, also one nobody awaits (a failed write's own, a
            # ranged command's result): mark its error seen, or asyncio logs it as never retrieved.
            waiter.future.exception()

    async def _await(self, waiter: _Waiter, timeout_s: float, what: str) -> Reply:
        try:
            # asyncio.timeout, not wait_for: in 3.11 wait_for loses a cancellation that arrives
            # as the answer does, and a cancelled client would carry on.
            async with asyncio.timeout(timeout_s):
                return await waiter.future
        except TimeoutError:
            raise LinkError(
                f"Nanomodem on {self._name}: no {what} to {_show(waiter.command)} "
                f"within {timeout_s:.2f} s"
            ) from None

    def _write(self, command: bytes) -> None:
        if self._port is None:
            raise LinkError(f"Nanomodem on {self._name}: link down")
        try:
            self._port.write(command)
        except (serial.SerialException, OSError) as err:
            self._link_lost(self._generation, err)
            raise LinkError(f"Nanomodem on {self._name}: write failed: {err}") from err

    def _on_port_bytes(self, generation: int, data: bytes) -> None:
        if generation != self._generation:
            return  # late bytes from a port already given up
        for reply in self._parser.feed(data):
            self._dispatch(reply)

    def _dispatch(self, reply: Reply) -> None:
        if isinstance(reply, Received):
            if self._received.full():
                dropped = self._received.get_nowait()
                _log.warning("Nanomodem on %s: receive queue full, dropped %r", self._name, dropped)
            self._received.put_nowait(reply)
            return
        for waiter in self._waiters:
            if waiter.future.done():
                continue
            if isinstance(reply, Error) and waiter.takes_error:
                waiter.future.set_exception(
                    LinkError(f"Nanomodem on {self._name}: {_show(waiter.command)} answered E")
                )
                return
            if waiter.matches(reply):
                waiter.future.set_result(reply)
                return
        _log.debug("Nanomodem on %s: unsolicited %r", self._name, reply)

    def _try_open(self) -> None:
        self._timer = None
        if self._closing or self.up:
            return
        assert self._loop is not None
        self._generation += 1
        generation = self._generation
        port: _Port
        if isinstance(self._port_spec, str):
            loop = self._loop

            def on_bytes(data: bytes) -> None:
                # RuntimeError: the loop closed under a dying reader thread.
                with contextlib.suppress(RuntimeError):
                    loop.call_soon_threadsafe(self._on_port_bytes, generation, data)

            def on_lost(err: Exception) -> None:
                with contextlib.suppress(RuntimeError):
                    loop.call_soon_threadsafe(self._link_lost, generation, err)

            port = _SerialPort(self._port_spec, self._baudrate, on_bytes, on_lost)
        else:
            port = _StreamPort(
                self._port_spec,
                self._loop,
                lambda data: self._on_port_bytes(generation, data),
                lambda err: self._link_lost(generation, err),
            )
        try:
            port.open()
        except (serial.SerialException, OSError, ValueError) as err:
            if not self._down_logged:
                _log.warning(
                    "Nanomodem on %s: cannot open (%s); retrying every %.1f s",
                    self._name,
                    err,
                    self._reopen_interval_s,
                )
                self._down_logged = True
            self._timer = self._loop.call_later(self._reopen_interval_s, self._try_open)
            return
        self._port = port
        self._parser = ReplyParser()
        self._up.set()
        if self._down_logged:
            _log.warning("Nanomodem on %s: link back up", self._name)
        self._down_logged = False
        if isinstance(self._port_spec, str) and "://" not in self._port_spec:
            self._timer = self._loop.call_later(self._reopen_interval_s, self._watch_path)

    def _watch_path(self) -> None:
        """Some USB serial drivers keep a vanished device readable-but-silent: watch the path."""
        self._timer = None
        assert self._loop is not None and isinstance(self._port_spec, str)
        if not self.up:
            return
        if not os.path.exists(self._port_spec):
            self._link_lost(self._generation, FileNotFoundError(self._port_spec))
            return
        self._timer = self._loop.call_later(self._reopen_interval_s, self._watch_path)

    def _link_lost(self, generation: int, err: Exception) -> None:
        if generation != self._generation or not self.up:
            return
        _log.warning(
            "Nanomodem on %s: link lost (%s); retrying every %.1f s",
            self._name,
            err,
            self._reopen_interval_s,
        )
        self._down_logged = True
        self._shut_port(LinkError(f"Nanomodem on {self._name}: link lost: {err}"))
        if self._timer is not None:
            self._timer.cancel()
        assert self._loop is not None
        self._timer = self._loop.call_later(self._reopen_interval_s, self._try_open)

    def _shut_port(self, reason: LinkError) -> None:
        self._up.clear()
        self._generation += 1
        port, self._port = self._port, None
        if port is not None:
            port.close()
        for waiter in self._waiters:
            if not waiter.future.done():
                waiter.future.set_exception(reason)


def _show(command: bytes) -> str:
    """A command for messages: its header only (payloads are binary)."""
    head = command[:7] if command[1:2] in (b"U", b"M") else command[:5]
    return repr(head.decode("ascii", "replace"))
