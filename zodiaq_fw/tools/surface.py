"""`zodiaq-fw surface`: the operator's console that sends authenticated commands over the Nanomodem.

Operator syntax -> link command (parse_command_line), one command -> one acknowledged exchange with
retries (SurfaceClient), an exchange -> one line of text (format_exchange), and the command-line
front end (surface_main: one-shot or interactive). Every transmission of a command carries the same
sequence number and the same bytes, so the robot executes it once however many replies are lost
(auth.ReplayGuard answers a repeat without acting on it). Frames: link/frames.py; modem timing:
hardware.md section 7.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import os
import queue
import random
import re
import sys
import threading
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn, TextIO, TypeVar

import serial  # type: ignore[import-untyped]  # pyserial ships no type hints

from zodiaq_fw.control.helm import MISSION_MODE_CODE, MODE_CODES
from zodiaq_fw.control.safety import FailsafeKind
from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.drivers.nanomodem_protocol import ADDRESS_MAX, Received
from zodiaq_fw.errors import LinkError, ZodiaqError
from zodiaq_fw.geometry import N_MOTORS
from zodiaq_fw.link import frames
from zodiaq_fw.link.auth import KEY_LEN
from zodiaq_fw.link.commands import (
    ACCEL_SCALE,
    DEPTH_SCALE,
    DURATION_SCALE,
    ROTATE_SCALE,
    AccelCommand,
    CameraAction,
    CameraCommand,
    ClearCommand,
    Command,
    CommandLimits,
    DepthCommand,
    HeadingCommand,
    HoldCommand,
    MissionAbortCommand,
    MissionId,
    MissionStartCommand,
    MotorsCommand,
    RotateCommand,
    StatusCommand,
    StopCommand,
    SurfaceCommand,
    ZeroDepthCommand,
    validate,
)
from zodiaq_fw.link.keyfile import SequenceStore, load_key

_log = logging.getLogger(__name__)

_PROG = "zodiaq-fw surface"
PROMPT = "zodiaq> "
DEFAULT_RETRIES = 5
RETRY_JITTER_S = 1.0  # a retry waits a random 0..1 s: longer than a command's 0.45 s air time
DEFAULT_REPLY_TIMEOUT_S = 4.0

# Largest magnitudes the frame fields hold (commands.py table), so a bad value is refused here, in
# the operator's words, rather than by the encoder.
_MAX_DEPTH_FIELD_M = 0xFFFF / DEPTH_SCALE
_MAX_ROTATE_FIELD_DEG = 0x7FFF / ROTATE_SCALE
_MAX_ACCEL_FIELD_MPS2 = 0x7FFF / ACCEL_SCALE
_MAX_DURATION_FIELD_S = 0xFFFF / DURATION_SCALE
_Choice = TypeVar("_Choice", MissionId, CameraAction)
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")

_NO_ARG_COMMANDS: dict[str, Command] = {
    "status": StatusCommand(),
    "hold": HoldCommand(),
    "stop": StopCommand(),
    "surface": SurfaceCommand(),
    "zero-depth": ZeroDepthCommand(),
    "clear": ClearCommand(),
}

MODE_NAMES = {code: mode.value for mode, code in MODE_CODES.items()} | {
    MISSION_MODE_CODE: "MISSION"
}
"""The daemon's mode numbers as sent in every reply's status."""

SYNTAX = {
    "status": "status",
    "hold": "hold",
    "depth": "depth M  (metres, positive down)",
    "heading": "heading DEG  (compass, clockwise from north)",
    "rotate": "rotate +-DEG  (positive clockwise)",
    "accel": "accel X Y [SECONDS]  (m/s^2 in the mission frame; default until changed)",
    "stop": "stop  (motors off)",
    "surface": "surface",
    "motors": "motors N=T [N=T ...]  (motor 1..12, throttle -1..1; e.g. motors 6=-0.5 10=0.5)",
    "mission": "mission start square|straight|crawl|descend_scan | mission abort",
    "zero-depth": "zero-depth  (present pressure is depth 0)",
    "camera": "camera start|stop|still",
    "clear": "clear  (unlatch failsafes whose cause is gone)",
}
"""Operator syntax of every command, keyed by its first word (also the interactive help)."""


# --- operator syntax ------------------------------------------------------------------------------


def _fail(word: str, problem: str) -> NoReturn:
    raise ValueError(f"{word}: {problem}; syntax: {SYNTAX[word]}")


def _number(word: str, token: str, what: str) -> float:
    if _NUMBER.fullmatch(token) is None:
        _fail(word, f"{what} {token!r} is not a number")
    value = float(token)
    if not math.isfinite(value):
        _fail(word, f"{what} {token!r} is not a finite number")
    return value


def _within(word: str, value: float, lo: float, hi: float, what: str, unit: str) -> None:
    if not lo <= value <= hi:
        _fail(word, f"{what} {value:g}{unit} outside {lo:g}..{hi:g}{unit}")


def _arity(word: str, args: list[str], lo: int, hi: int) -> None:
    if not lo <= len(args) <= hi:
        want = f"{lo}" if lo == hi else f"{lo} to {hi}"
        _fail(word, f"want {want} argument{'' if hi == 1 else 's'}, got {len(args)}")


def _choice(word: str, token: str, enum: type[_Choice], what: str) -> _Choice:
    try:
        return enum[token.upper()]
    except KeyError:
        _fail(word, f"unknown {what} {token!r}")


def _motors(args: list[str]) -> MotorsCommand:
    if not args:
        _fail("motors", "want at least one N=T")
    throttle_by_motor: dict[int, float] = {}
    for arg in args:
        number, sep, throttle = arg.partition("=")
        if not sep or not number.isdigit():
            _fail("motors", f"{arg!r} is not N=T")
        motor = int(number)
        if not 1 <= motor <= N_MOTORS:
            _fail("motors", f"motor {motor} not in 1..{N_MOTORS}")
        if motor in throttle_by_motor:
            _fail("motors", f"motor {motor} given twice")
        value = _number("motors", throttle, f"M{motor} throttle")
        _within("motors", value, -1.0, 1.0, f"M{motor} throttle", "")
        throttle_by_motor[motor] = value
    return MotorsCommand.of(throttle_by_motor)


def _parse(word: str, args: list[str]) -> Command:
    match word:
        case "status" | "hold" | "stop" | "surface" | "zero-depth" | "clear":
            _arity(word, args, 0, 0)
            return _NO_ARG_COMMANDS[word]
        case "depth":
            _arity(word, args, 1, 1)
            depth_m = _number(word, args[0], "M")
            _within(word, depth_m, 0.0, _MAX_DEPTH_FIELD_M, "M", " m")
            return DepthCommand(depth_m)
        case "heading":
            _arity(word, args, 1, 1)
            return HeadingCommand(_number(word, args[0], "DEG"))
        case "rotate":
            _arity(word, args, 1, 1)
            delta_deg = _number(word, args[0], "DEG")
            lim = _MAX_ROTATE_FIELD_DEG
            _within(word, delta_deg, -lim, lim, "DEG", " deg")
            return RotateCommand(delta_deg)
        case "accel":
            _arity(word, args, 2, 3)
            lim = _MAX_ACCEL_FIELD_MPS2
            x_mps2 = _number(word, args[0], "X")
            _within(word, x_mps2, -lim, lim, "X", " m/s^2")
            y_mps2 = _number(word, args[1], "Y")
            _within(word, y_mps2, -lim, lim, "Y", " m/s^2")
            if len(args) == 2:
                return AccelCommand(x_mps2, y_mps2)
            duration_s = _number(word, args[2], "SECONDS")
            if duration_s <= 0.0:
                _fail(word, f"SECONDS {duration_s:g} must be above 0")
            _within(word, duration_s, 0.0, _MAX_DURATION_FIELD_S, "SECONDS", " s")
            return AccelCommand(x_mps2, y_mps2, duration_s)
        case "motors":
            return _motors(args)
        case "mission":
            if args[:1] == ["abort"]:
                _arity(word, args, 1, 1)
                return MissionAbortCommand()
            if args[:1] != ["start"]:
                _fail(word, "want 'start NAME' or 'abort'")
            _arity(word, args, 2, 2)
            return MissionStartCommand(_choice(word, args[1], MissionId, "mission"))
        case "camera":
            _arity(word, args, 1, 1)
            return CameraCommand(_choice(word, args[0], CameraAction, "camera action"))
    raise ValueError(f"unknown command {word!r}; commands: {', '.join(SYNTAX)} (type help)")


def _limit_text(cmd: Command, limits: CommandLimits) -> str:
    """The robot limit that an OUT_OF_RANGE from validate() refers to, in operator words."""
    match cmd:
        case DepthCommand():
            return f"depth 0..{limits.max_depth_m:g} m"
        case RotateCommand():
            return f"rotation within +-{limits.max_rotate_deg:g} deg"
        case AccelCommand():
            return (
                f"|(X, Y)| <= {limits.max_accel_mps2:g} m/s^2, "
                f"SECONDS <= {limits.max_duration_s:g} s"
            )
        case MotorsCommand():
            return f"|throttle| <= {limits.cap:g}"
    return "the robot's limits"


def parse_command_line(text: str, limits: CommandLimits | None = None) -> Command:
    """The link command for one line of operator syntax (SYNTAX); ValueError with one line if bad.

    Words are case-insensitive. With limits, values the robot would refuse as OUT_OF_RANGE are
    refused here (commands.validate), so the operator hears it at once, not after a round trip.
    """
    words = text.lower().split()
    if not words:
        raise ValueError(f"empty command; commands: {', '.join(SYNTAX)} (type help)")
    cmd = _parse(words[0], words[1:])
    if limits is not None and (reason := validate(cmd, limits)) is not None:
        raise ValueError(
            f"{describe_command(cmd)}: beyond the robot's limits ({reason.name}); "
            f"want {_limit_text(cmd, limits)}"
        )
    return cmd


def describe_command(cmd: Command) -> str:
    """cmd in operator syntax with units, e.g. "depth 1.5 m", "motors 6=-0.5 10=0.5"."""
    match cmd:
        case DepthCommand(depth_m=depth_m):
            return f"depth {depth_m:g} m"
        case HeadingCommand(heading_deg=heading_deg):
            return f"heading {heading_deg:g} deg"
        case RotateCommand(delta_deg=delta_deg):
            return f"rotate {delta_deg:+g} deg"
        case AccelCommand(x_mps2=x, y_mps2=y, duration_s=duration_s):
            timed = "" if duration_s is None else f" for {duration_s:g} s"
            return f"accel {x:g} {y:g} m/s^2{timed}"
        case MotorsCommand(throttles=throttles):
            pairs = [f"{i}={t:g}" for i, t in enumerate(throttles, start=1) if t != 0.0]
            return "motors " + (" ".join(pairs) if pairs else "all=0")
        case MissionStartCommand(mission=mission):
            return f"mission start {MissionId(mission).name.lower()}"
        case MissionAbortCommand():
            return "mission abort"
        case ZeroDepthCommand():
            return "zero-depth"
        case CameraCommand(action=action):
            return f"camera {CameraAction(action).name.lower()}"
    return cmd.ID.name.lower()


# --- the exchange ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Exchange:
    """One command and how it went; reply None = no reply after every attempt."""

    command: Command
    seq: int
    reply: frames.Reply | None
    attempts: int  # transmissions of the frame, 1 + retries used
    range_m: float | None  # latest one-way range from a modem-level ack, m; None if none came
    elapsed_s: float


@dataclass
class SurfaceStats:
    """Counters over a client's life."""

    sent: int = 0  # commands sent (send() calls), however many attempts each took
    acked: int = 0  # commands that got their reply (ACK or NAK)
    retries: int = 0  # retransmissions


class SurfaceClient:
    """Sends commands to one robot and waits for their replies, retrying with the same frame."""

    def __init__(
        self,
        modem: Nanomodem,
        robot_address: int,
        key: bytes,
        seq_store: SequenceStore,
        retries: int = DEFAULT_RETRIES,
        reply_timeout_s: float = DEFAULT_REPLY_TIMEOUT_S,
        rng: random.Random | None = None,
        retry_jitter_s: float = RETRY_JITTER_S,
    ) -> None:
        if not 0 <= robot_address <= ADDRESS_MAX:
            raise ValueError(f"robot address {robot_address} outside 0..{ADDRESS_MAX}")
        if len(key) != KEY_LEN:
            raise ValueError(f"link key is {len(key)} bytes, want {KEY_LEN}")
        if retries < 0:
            raise ValueError(f"retries {retries} is negative")
        if not (math.isfinite(reply_timeout_s) and reply_timeout_s > 0.0):
            raise ValueError(f"reply timeout {reply_timeout_s!r} s must be a positive number")
        self._modem = modem
        self._robot = robot_address
        self._key = key
        self._seq_store = seq_store
        self._retries = retries
        self._reply_timeout_s = reply_timeout_s
        self._rng = rng if rng is not None else random.Random()
        self._retry_jitter_s = retry_jitter_s
        self._lock = asyncio.Lock()  # one exchange at a time: seqs go out in order
        self.stats = SurfaceStats()
        self.sent_frames: deque[bytes] = deque(maxlen=1000)  # newest first-transmissions

    @property
    def modem(self) -> Nanomodem:
        return self._modem

    async def send(self, cmd: Command) -> Exchange:
        """Send cmd and return how it went; raises AuthError only if the seq cannot be saved.

        ValueError if cmd does not fit a frame (parse_command_line never builds such a command).
        """
        async with self._lock:
            seq = self._seq_store.load() + 1
            frame = frames.encode_command(cmd, seq, self._key, self._robot)
            # Saved before the first transmission: after a crash the next seq is fresh, never one
            # the robot may already have executed with other bytes (it would drop them silently).
            self._seq_store.save(seq)
            self.stats.sent += 1
            self.sent_frames.append(frame)
            loop = asyncio.get_running_loop()
            t0_s = loop.time()
            range_m: float | None = None
            reply: frames.Reply | None = None
            attempts = 0
            while reply is None and attempts <= self._retries:
                if attempts:
                    self.stats.retries += 1
                    _log.info("seq %d: no reply, retry %d of %d", seq, attempts, self._retries)
                    # A random pause first: two stations whose packets collided would otherwise
                    # retry in step and collide again, every time.
                    await asyncio.sleep(self._rng.uniform(0.0, self._retry_jitter_s))
                attempts += 1
                try:
                    acked_range_m = await self._modem.unicast_ack(self._robot, frame)
                except LinkError as err:
                    _log.warning("seq %d: attempt %d failed: %s", seq, attempts, err)
                    # The frame may still have gone out: give the reply its full time.
                    reply = await self._await_reply(seq, self._reply_timeout_s)
                    continue
                if acked_range_m is None:
                    # #TO came 4 s after the packet: a reply sent after the robot heard the
                    # frame (its ack lost on the way back) is already queued, or it is not coming.
                    reply = await self._await_reply(seq, 0.0)
                    continue
                range_m = acked_range_m
                reply = await self._await_reply(seq, self._reply_timeout_s)
            if reply is not None:
                self.stats.acked += 1
            return Exchange(cmd, seq, reply, attempts, range_m, loop.time() - t0_s)

    async def _await_reply(self, seq: int, timeout_s: float) -> frames.Reply | None:
        """The first authentic reply echoing seq within timeout_s (0: only what is queued)."""
        received = self._modem.received()
        deadline_s = asyncio.get_running_loop().time() + timeout_s
        while True:
            try:
                packet = received.get_nowait()
            except asyncio.QueueEmpty:
                remaining_s = deadline_s - asyncio.get_running_loop().time()
                if remaining_s <= 0.0:
                    return None
                try:
                    packet = await asyncio.wait_for(received.get(), remaining_s)
                except TimeoutError:
                    return None
            reply = self._reply_to(seq, packet)
            if reply is not None:
                return reply

    def _reply_to(self, seq: int, packet: Received) -> frames.Reply | None:
        try:
            reply = frames.decode_reply(packet.payload, self._key, self._robot)
        except LinkError as err:  # FrameError or AuthError: noise, another link, a forgery
            _log.debug("ignored %s packet of %d bytes: %s", packet.kind, len(packet.payload), err)
            return None
        if reply.seq != seq:
            _log.debug("ignored a reply to seq %d while waiting for %d", reply.seq, seq)
            return None
        return reply


def _or_unknown(value: float | None, fmt: str, unit: str) -> str:
    return "unknown" if value is None else f"{value:{fmt}} {unit}"


def format_status(status: frames.Status) -> str:
    """A reply's status on one line: depth, heading, mode, failsafes, supply."""
    mode = MODE_NAMES.get(status.mode, str(status.mode))
    # Rounded before wrapping, so 359.99 deg reads 0.0 deg as on a compass, not 360.0.
    heading_deg = None if status.heading_deg is None else round(status.heading_deg, 1) % 360.0
    failsafes = ",".join(k.label for k in FailsafeKind if status.failsafes >> k & 1) or "none"
    unknown = status.failsafes & ~sum(1 << k for k in FailsafeKind)
    if unknown:
        failsafes += f",{unknown:#06x}"
    return (
        f"depth {_or_unknown(status.depth_m, '.2f', 'm')} "
        f"heading {_or_unknown(heading_deg, '.1f', 'deg')} mode {mode} "
        f"failsafes {failsafes} supply {_or_unknown(status.supply_v, '.1f', 'V')}"
    )


def format_exchange(ex: Exchange) -> str:
    """One line, e.g. "seq 42 depth 1.5 m -> ACK | <status> | range 14.2 m | 1 attempt, 2.4 s"."""
    parts = [f"seq {ex.seq} {describe_command(ex.command)} -> "]
    if ex.reply is None:
        parts[0] += "no reply"
    else:
        reason = ex.reply.reason
        parts[0] += "ACK" if reason is None else f"NAK {reason.name}"
        parts.append(format_status(ex.reply.status))
    parts.append(f"range {_or_unknown(ex.range_m, '.1f', 'm')}")
    parts.append(f"{ex.attempts} attempt{'' if ex.attempts == 1 else 's'}, {ex.elapsed_s:.1f} s")
    return " | ".join(parts)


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
        epilog="commands: " + "; ".join(SYNTAX.values()),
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
        help=f"retries per command (default {DEFAULT_RETRIES})",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=DEFAULT_REPLY_TIMEOUT_S,
        help="reply timeout after the modem's ack, s (default 4)",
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
        # Daemon: a thread blocked in input() must not keep the process alive after Ctrl-C.
        self._thread = threading.Thread(target=self._serve, name="surface-console", daemon=True)
        self._thread.start()

    async def read_line(self, prompt: str) -> str | None:
        """The next line typed, None at end of input."""
        future: asyncio.Future[str | None] = self._loop.create_future()
        self._requests.put((prompt, future))
        return await future

    def close(self) -> None:
        self._requests.put(None)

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
    return "\n".join(["commands:", *(f"  {s}" for s in SYNTAX.values()), "  help | quit"])


async def _interactive(
    client: SurfaceClient,
    read_line: Callable[[str], Awaitable[str | None]],
    out: TextIO,
    err: TextIO,
) -> int:
    while True:
        line = await read_line(PROMPT)
        if line is None:
            print(file=out)
            return 0
        text = line.strip()
        if not text:
            continue
        if text.lower() in ("quit", "exit"):
            return 0
        if text.lower() in ("help", "?"):
            print(_help_text(), file=out)
            continue
        try:
            cmd = parse_command_line(text)
        except ValueError as error:
            print(error, file=err)
            continue
        try:
            exchange = await client.send(cmd)
        except ZodiaqError as error:
            print(f"{_PROG}: {error}", file=err)
            continue
        print(format_exchange(exchange), file=out, flush=True)


async def _session(
    port: str,
    robot: int,
    key: bytes,
    store: SequenceStore,
    retries: int,
    timeout_s: float,
    cmd: Command | None,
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
        client = SurfaceClient(modem, robot, key, store, retries, timeout_s)
        if cmd is not None:
            try:
                exchange = await client.send(cmd)
            except ZodiaqError as error:
                print(f"{_PROG}: {error}", file=sys.stderr)
                return 2
            print(format_exchange(exchange), flush=True)
            return 0 if exchange.reply is not None and exchange.reply.ack else 1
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


def surface_main(argv: list[str]) -> int:
    """`zodiaq-fw surface ...`; 0 ACK (or a clean interactive exit), 1 NAK / no reply, 2 bad use."""
    try:
        args = _arg_parser().parse_args(argv)
        robot = _robot_address(args.robot)
        if args.retries < 0:
            raise _UsageError(f"--retries {args.retries}: want 0 or more")
        if not (math.isfinite(args.timeout) and args.timeout > 0.0):
            raise _UsageError(f"--timeout {args.timeout:g}: want a positive number of seconds")
        try:
            cmd = parse_command_line(" ".join(args.command)) if args.command else None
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
        return asyncio.run(_session(args.port, robot, key, store, args.retries, args.timeout, cmd))
    except KeyboardInterrupt:
        print(file=sys.stderr)
        return 130
