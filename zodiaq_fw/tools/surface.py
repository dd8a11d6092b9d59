"""`zodiaq-fw surface`: the operator's console that sends authenticated commands over the Nanomodem.

Operator syntax -> link command (link/registry.py), the queue and its delivery (link/delivery.py
on the modem: tools/surface_client.py), and the command-line front end here: one command and
exit, or an interactive prompt that keeps taking commands while earlier ones are retried
(urgent ones jump the queue; `queue` shows it). Frames: link/frames.py; modem timing:
hardware.md section 7.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import queue
import sys
import threading
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import NoReturn, TextIO

import serial  # type: ignore[import-untyped]  # pyserial ships no type hints

from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.drivers.nanomodem_protocol import ADDRESS_MAX
from zodiaq_fw.errors import LinkError, ZodiaqError
from zodiaq_fw.link import registry
from zodiaq_fw.link.delivery import Order, Outcome
from zodiaq_fw.link.keyfile import SequenceStore, load_key
from zodiaq_fw.tools.surface_client import (
    DEFAULT_RETRIES,
    SurfaceClient,
    format_status,
    order_line,
    queue_lines,
)

_PROG = "zodiaq-fw surface"
PROMPT = "zodiaq> "
__all__ = ["PROMPT", "format_status", "surface_main"]


# --- command line ---------------------------------------------------------------------------------


class _UsageError(Exception):
    """A bad command line; the message is one line."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise _UsageError(f"{message} (see --help)")


def default_seq_path(robot_address: int) -> Path:
    """~/.local/state/zodiaq/surface-<robot>.seq: one seq file per robot on this machine."""
    return Path.home() / ".local" / "state" / "zodiaq" / f"surface-{robot_address}.seq"


def _arg_parser() -> _Parser:
    parser = _Parser(
        prog=_PROG,
        description="Send authenticated commands to the robot over the surface Nanomodem. "
        "Options come first; without COMMAND an interactive prompt starts.",
        epilog="commands: " + "; ".join(registry.SYNTAX.values()),
    )
    parser.add_argument("--port", required=True, help="surface modem's serial device or URL")
    parser.add_argument("--robot", required=True, help="robot modem address 0..255")
    parser.add_argument("--key", required=True, help="link key file (64 hex digits, mode 0600)")
    parser.add_argument(
        "--seq-file", help="sequence file (default ~/.local/state/zodiaq/surface-ROBOT.seq)"
    )
    parser.add_argument(
        "--retries",
        type=int,
        default=DEFAULT_RETRIES,
        help=f"retries per command, 0..15 (default {DEFAULT_RETRIES})",
    )
    parser.add_argument(
        "--range",
        type=float,
        default=None,
        metavar="M",
        help="acoustic range of the link, m: warn when the robot is beyond 80 %% of it",
    )
    parser.add_argument(
        "command", nargs=argparse.REMAINDER, metavar="COMMAND ...", help="one command, then exit"
    )
    return parser


def _robot_address(text: str) -> int:
    if not text.isdigit() or int(text) > ADDRESS_MAX:
        raise _UsageError(f"--robot {text!r}: want a modem address 0..{ADDRESS_MAX}")
    return int(text)


def _check_port(port: str) -> None:
    """Fail with one line now, rather than let the driver retry a missing device forever."""
    if "://" not in port and not os.path.exists(port):
        raise _UsageError(f"--port {port}: no such device")
    try:
        serial.serial_for_url(port, baudrate=9600, timeout=0).close()
    except (serial.SerialException, OSError, ValueError) as err:
        raise _UsageError(f"--port {port}: cannot open ({err})") from err


def _seq_store(path: Path) -> SequenceStore:
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as err:
        raise _UsageError(
            f"sequence file {path}: cannot create its directory ({err.strerror})"
        ) from err
    store = SequenceStore(path)
    store.load()  # AuthError now, before the modem is touched, if the file cannot be trusted
    return store


class _ConsoleInput:
    """input() on a daemon thread, one line per request, so the loop keeps serving the modem."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._requests: queue.SimpleQueue[tuple[str, asyncio.Future[str | None]] | None]
        self._requests = queue.SimpleQueue()
        self._pending: asyncio.Future[str | None] | None = None
        # Daemon: a thread blocked in input() must not keep the process alive after Ctrl-C.
        self._thread = threading.Thread(target=self._serve, name="surface-console", daemon=True)
        self._thread.start()

    async def read_line(self, prompt: str) -> str | None:
        """The next line typed, None at end of input."""
        future: asyncio.Future[str | None] = self._loop.create_future()
        self._pending = future
        self._requests.put((prompt, future))
        return await future

    def close(self) -> None:
        """End the thread; wait for it unless it is blocked in input()."""
        self._requests.put(None)
        pending = self._pending
        if pending is None or (pending.done() and not pending.cancelled()):
            # Idle between lines (a line answered its request): it takes the None at once, so
            # the join cannot block, and "ended" is a fact when the session returns.
            self._thread.join()

    def _serve(self) -> None:
        while (request := self._requests.get()) is not None:
            prompt, future = request
            try:
                line: str | None = input(prompt)
            except (EOFError, OSError, ValueError):  # end of input, or stdin closed under us
                line = None
            self._loop.call_soon_threadsafe(_resolve, future, line)


def _resolve(future: asyncio.Future[str | None], line: str | None) -> None:
    if not future.done():
        future.set_result(line)


def _help_text() -> str:
    return "\n".join(
        ["commands:", *(f"  {line}" for line in registry.help_lines()), "  queue | help | quit"]
    )


def _line(client: SurfaceClient, order: Order) -> str:
    return order_line(order, client.range_warning(order.range_m))


async def _interactive(
    client: SurfaceClient,
    read_line: Callable[[str], Awaitable[str | None]],
    out: TextIO,
    err: TextIO,
) -> int:
    """Read commands while earlier ones are delivered; print each one's ending as it comes."""
    client.on_update = lambda order: print(_line(client, order), file=out, flush=True)
    delivery = asyncio.create_task(client.run())
    try:
        while True:
            line = await read_line(PROMPT)
            text = "quit" if line is None else line.strip()
            if not text:
                continue
            if text.lower() in ("quit", "exit"):
                break
            if text.lower() in ("help", "?"):
                print(_help_text(), file=out)
                continue
            if text.lower() == "queue":
                print("\n".join(queue_lines(client.dispatcher)), file=out, flush=True)
                continue
            try:
                entry, cmd = registry.parse_line(text)
                order = client.submit(cmd, broadcast=entry.broadcast)
            except ValueError as error:
                print(error, file=err)
                continue
            place = (order.priority, order.ticket)
            ahead = sum(1 for o in client.dispatcher.live() if (o.priority, o.ticket) < place)
            print(
                f"#{order.ticket} {registry.describe_command(cmd)}: queued"
                + (" (urgent: goes first)" if order.urgent else "")
                + (f" behind {ahead}" if ahead else ""),
                file=out,
                flush=True,
            )
        if not client.idle():
            print("waiting for the commands still in flight (Ctrl-C leaves them)", file=out)
            await client.until(client.idle)
        if line is None:
            print(file=out)
        return 0
    finally:
        delivery.cancel()


async def _session(
    port: str,
    robot: int,
    key: bytes,
    store: SequenceStore,
    retries: int,
    range_m: float | None,
    parsed: tuple[registry.Entry, registry.Command] | None,
) -> int:
    """Open the modem, check it answers, then one command (exit status) or the prompt."""
    modem = Nanomodem(port)
    await modem.open()
    console: _ConsoleInput | None = None
    try:
        try:
            own = await modem.status()
        except LinkError as error:
            print(f"{_PROG}: modem on {port} does not answer $? ({error})", file=sys.stderr)
            return 2
        if own.address == robot:
            print(f"{_PROG}: surface modem on {port} has the robot's address", file=sys.stderr)
            return 2
        client = SurfaceClient(modem, robot, key, store, retries, acoustic_range_m=range_m)
        if parsed is not None:
            return await _one_shot(client, *parsed)
        print(
            f"surface modem {own.address:03d} ({own.supply_v:.1f} V) on {port}, robot {robot:03d}, "
            f"last seq {store.load()}; type help",
            flush=True,
        )
        console = _ConsoleInput(asyncio.get_running_loop())
        return await _interactive(client, console.read_line, sys.stdout, sys.stderr)
    finally:
        if console is not None:
            console.close()
        await modem.close()


async def _one_shot(client: SurfaceClient, entry: registry.Entry, cmd: registry.Command) -> int:
    """Send one command; an UNKNOWN ending waits for the status poll that may settle it."""
    delivery = asyncio.create_task(client.run())
    try:
        try:
            order = await client.send(cmd, broadcast=entry.broadcast)
            if order.outcome is Outcome.UNKNOWN:
                print(_line(client, order), flush=True)
                await client.until(lambda: order.executed is not None or client.idle())
                if order.outcome is Outcome.UNKNOWN:
                    return 1
        except ZodiaqError as error:
            print(f"{_PROG}: {error}", file=sys.stderr)
            return 2
        print(_line(client, order), flush=True)
        return 0 if order.outcome is Outcome.EXECUTED else 1
    finally:
        delivery.cancel()


def surface_main(argv: list[str]) -> int:
    """`zodiaq-fw surface ...`: 0 executed (or a clean interactive exit), 1 not, 2 bad use."""
    try:
        args = _arg_parser().parse_args(argv)
        robot = _robot_address(args.robot)
        if not 0 <= args.retries <= DEFAULT_RETRIES:
            raise _UsageError(f"--retries {args.retries}: want 0..{DEFAULT_RETRIES}")
        if args.range is not None and not (math.isfinite(args.range) and args.range > 0.0):
            raise _UsageError(f"--range {args.range:g}: want a positive number of metres")
        try:
            cmd = registry.parse_line(" ".join(args.command)) if args.command else None
        except ValueError as error:
            raise _UsageError(str(error)) from error
        key = load_key(args.key)
        store = _seq_store(Path(args.seq_file) if args.seq_file else default_seq_path(robot))
        _check_port(args.port)
    except (_UsageError, ZodiaqError) as error:
        print(f"{_PROG}: {error}", file=sys.stderr)
        return 2
    except SystemExit as done:  # --help
        return done.code if isinstance(done.code, int) else 0
    try:
        return asyncio.run(_session(args.port, robot, key, store, args.retries, args.range, cmd))
    except KeyboardInterrupt:
        print(file=sys.stderr)
        return 130
