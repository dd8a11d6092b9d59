"""The simulated Nanomodem's serial line runs at 9600 Bd, and its ranges are times of flight.

hardware.md section 7: 9600 baud 8N1 (10 bits a byte: 1.0417 ms), a command times out on a gap of
more than ~2 ms between two of its bytes (answered ``E``), and ``#RxxxTyyyyy`` reports the time of
flight in 31.25 us ticks. Here the line is driven byte by byte on the virtual-time loop (the
firmware's clock in every simulated run), through the firmware's Nanomodem driver, on a clock
that runs every callback late (a loaded wall-clock run), and over a real pty in real time.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import os
import time
from collections.abc import Awaitable, Callable
from typing import TypeVar

import numpy as np
import pytest

from hw_sim.acoustic import AcousticChannel
from hw_sim.modem import SimNanomodem
from hw_sim.pty_bridge import open_pty_modem
from hw_sim.vtime import VirtualTimeLoop
from zodiaq_fw.drivers.nanomodem import TX_GUARD_S, Nanomodem
from zodiaq_fw.drivers.nanomodem_protocol import Received

T = TypeVar("T")
BYTE_S = 10 / 9600
"""One byte on the line: start bit, 8 data bits, stop bit at 9600 Bd = 1.0417 ms."""
ROBOT_AT = np.array([0.0, 0.0, -1.0])
SURFACE_AT = np.array([30.0, 40.0, -1.0])  # 50 m away: 33.3 ms of flight at 1500 m/s
STATUS_12V = b"#A001V52429\r\n"  # 12 V = 52429 counts; 13 bytes
PAYLOAD_19 = bytes(range(0x30, 0x30 + 19))
"""As long as the robot's reply frame."""


def run(main: Callable[[], Awaitable[T]]) -> T:
    loop = VirtualTimeLoop()
    try:
        return loop.run_until_complete(asyncio.wait_for(main(), timeout=600.0))
    finally:
        loop.close()


def modems(loop: asyncio.AbstractEventLoop) -> tuple[AcousticChannel, SimNanomodem, SimNanomodem]:
    """Robot modem 1 and surface modem 0, 50 m apart, on the loop's clock."""
    channel = AcousticChannel(np.random.default_rng(1), loop.call_at, loop.time)
    robot = SimNanomodem(1, channel, lambda: ROBOT_AT, loop.time)
    surface = SimNanomodem(0, channel, lambda: SURFACE_AT, loop.time)
    return channel, robot, surface


async def write_spaced(modem: SimNanomodem, data: bytes, gaps_s: list[float]) -> None:
    """Write ``data`` one byte at a time; ``gaps_s[i]`` between byte i and byte i + 1."""
    for i, b in enumerate(data):
        modem.write(bytes([b]))
        if i < len(data) - 1:
            await asyncio.sleep(gaps_s[i])


async def read_after(modem: SimNanomodem, wait_s: float) -> bytes:
    await asyncio.sleep(wait_s)
    return modem.read_available()


# --- the inter-byte gap ---------------------------------------------------------------------------


def test_a_command_sent_one_byte_every_1_04_ms_gets_its_answer() -> None:
    """26 bytes over 27 ms: refused by a timeout counted from the first byte, fine for the modem."""
    command = b"$U00019" + PAYLOAD_19  # to modem 000, the surface

    async def main() -> tuple[bytes, bytes, bytes, list[bytes], int]:
        loop = asyncio.get_running_loop()
        _, robot, surface = modems(loop)
        await write_spaced(robot, b"$?", [BYTE_S])
        status = await read_after(robot, 0.05)
        await write_spaced(robot, command, [BYTE_S] * (len(command) - 1))
        ack = await read_after(robot, 0.05)
        heard = await read_after(surface, 1.0)
        return status, ack, heard, list(robot.commands), robot.errors_n

    status, ack, heard, commands, errors_n = run(main)
    assert status == STATUS_12V, f"want the status line, got {status!r}"
    assert ack == b"$U00019\r\n", f"want the local ack, got {ack!r}"
    assert heard == b"#U19" + PAYLOAD_19 + b"\r\n", f"want the payload delivered, got {heard!r}"
    assert commands == [b"$?", command] and errors_n == 0, f"got {commands}, {errors_n} E"


def test_a_3_ms_gap_times_the_command_out_and_the_rest_is_strays_up_to_the_next_dollar() -> None:
    async def main() -> tuple[float, bytes, list[bytes], int]:
        loop = asyncio.get_running_loop()
        _, robot, _ = modems(loop)
        t0 = loop.time()
        # "$B0", 3 ms, then "2o" (strays once the command is dropped) and a whole "$?".
        gaps_s = [BYTE_S, BYTE_S, 0.003, BYTE_S, BYTE_S, BYTE_S]
        writing = asyncio.create_task(write_spaced(robot, b"$B02o$?", gaps_s))
        first = b""
        while not first:
            await asyncio.sleep(BYTE_S / 4)
            first = robot.read_available()
        got_e_s = loop.time() - t0
        await writing
        rest = await read_after(robot, 0.1)
        return got_e_s, first + rest, list(robot.commands), robot.errors_n

    got_e_s, out, commands, errors_n = run(main)
    # "$B0" is in at 3 byte times; E is printed 2 ms later; its first byte is out 1 byte later.
    want_s = 3 * BYTE_S + 0.002 + BYTE_S
    assert got_e_s == pytest.approx(want_s, abs=BYTE_S / 4), f"want E at {want_s}, got {got_e_s}"
    assert out == b"E\r\n" + STATUS_12V, f"want E, then the answer to $?, got {out!r}"
    assert commands == [b"$?"] and errors_n == 1, f"got {commands}, {errors_n} E"


@pytest.mark.parametrize(("gap_s", "refused"), [(0.0019, False), (0.0021, True)])
def test_the_timeout_is_about_2_ms_between_two_bytes(gap_s: float, refused: bool) -> None:
    async def main() -> bytes:
        _, robot, _ = modems(asyncio.get_running_loop())
        await write_spaced(robot, b"$?", [gap_s])
        return await read_after(robot, 0.05)

    got = run(main)
    want = b"E\r\n" if refused else STATUS_12V
    assert got == want, f"gap {gap_s * 1e3} ms: want {want!r}, got {got!r}"


def test_a_burst_write_reaches_the_modem_at_the_baud_rate() -> None:
    """The longest command (71 bytes) written at once takes 74 ms to arrive, with no gap."""
    command = b"$U00064" + bytes(range(64))

    async def main() -> tuple[float, bytes, list[bytes]]:
        loop = asyncio.get_running_loop()
        channel, robot, _ = modems(loop)
        t0 = loop.time()
        robot.write(command)
        robot.write(b"$?$")  # queued behind it on the line
        await asyncio.sleep(0.2)
        sent_s = channel.log[0].start_s - t0
        return sent_s, robot.read_available(), list(robot.commands)

    sent_s, out, commands = run(main)
    assert commands == [command, b"$?"], f"got {commands}"
    want_s = 71 * BYTE_S  # the packet leaves once the 71st byte is in
    assert sent_s == pytest.approx(want_s), f"want the unicast to leave at {want_s}, got {sent_s}"
    # Then "$?" is answered, and the last "$", left alone, times out 2 ms after it came.
    assert out == b"$U00064\r\n" + STATUS_12V + b"E\r\n", f"got {out!r}"


# --- output, through the firmware's driver --------------------------------------------------------


def test_the_driver_gets_its_answers_at_the_baud_rate() -> None:
    async def main() -> tuple[float, float, Received, float]:
        loop = asyncio.get_running_loop()
        channel, robot_sim, surface_sim = modems(loop)
        robot, surface = Nanomodem(robot_sim), Nanomodem(surface_sim)
        await robot.open()
        await surface.open()

        async def heard() -> tuple[Received, float]:
            return await robot.received().get(), loop.time()

        try:
            t0 = loop.time()
            await robot.status()
            status_s = loop.time() - t0
            listening = asyncio.create_task(asyncio.wait_for(heard(), 2.0))
            t0 = loop.time()
            await surface.unicast(1, PAYLOAD_19)
            unicast_s = loop.time() - t0
            got, got_s = await listening
            heard_s = got_s - (channel.log[-1].end_s + 50.0 / 1500.0)
        finally:
            await robot.close()
            await surface.close()
        return status_s, unicast_s, got, heard_s

    status_s, unicast_s, got, heard_s = run(main)
    # "$?" in (2 bytes), the 13-byte answer out: 15 byte times = 15.6 ms.
    assert status_s == pytest.approx(15 * BYTE_S), f"want 15 byte times, got {status_s} s"
    # "$U00119" + 19 bytes in (26), "$U00119" CR LF out (9), then the driver waits out the
    # 0.5425 s air time and its guard.
    want_s = 35 * BYTE_S + 0.5425 + TX_GUARD_S
    assert unicast_s == pytest.approx(want_s), f"want {want_s} s, got {unicast_s} s"
    assert got == Received("unicast", None, PAYLOAD_19), f"got {got!r}"
    # "#U19" + 19 + CR LF = 25 bytes after the packet's last bit reached the robot: 26 ms.
    assert heard_s == pytest.approx(25 * BYTE_S), f"want 25 byte times, got {heard_s} s"


def test_a_received_reply_comes_out_byte_by_byte() -> None:
    async def main() -> list[bytes]:
        loop = asyncio.get_running_loop()
        channel, robot, surface = modems(loop)
        surface.write(b"$U00119" + PAYLOAD_19)  # to modem 001, the robot
        await asyncio.sleep(0.1)
        surface.read_available()
        arrived_s = channel.log[-1].end_s + 50.0 / 1500.0
        samples = []
        for k in (0.5, 1.5, 12.5, 24.5, 25.5):
            await asyncio.sleep(max(0.0, arrived_s + k * BYTE_S - loop.time()))
            samples.append(robot.read_available())
        return samples

    samples = run(main)
    line = b"#U19" + PAYLOAD_19 + b"\r\n"
    want = [b"", line[:1], line[1:12], line[12:24], line[24:]]
    assert samples == want, f"want {want!r} at 0.5, 1.5, 12.5, 24.5, 25.5 byte times, got {samples}"


# --- ranges are times of flight, whatever the loop's lag ------------------------------------------


class LateScheduler:
    """A clock whose callbacks all run LATE_S after their time, as on a loaded wall-clock loop."""

    LATE_S = 0.02

    def __init__(self) -> None:
        self.now_s = 0.0
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._order = itertools.count()

    def schedule(self, at_s: float, callback: Callable[[], None]) -> None:
        heapq.heappush(
            self._queue, (max(at_s, self.now_s) + self.LATE_S, next(self._order), callback)
        )

    def time(self) -> float:
        return self.now_s

    def run_until(self, t_s: float) -> None:
        while self._queue and self._queue[0][0] <= t_s:
            at_s, _, callback = heapq.heappop(self._queue)
            self.now_s = at_s
            callback()
        self.now_s = t_s


@pytest.mark.parametrize("command", [b"$P000", b"$M00002hi"])
def test_ranges_ignore_the_loops_lag(command: bytes) -> None:
    clock = LateScheduler()
    channel = AcousticChannel(np.random.default_rng(1), clock.schedule, clock.time)
    robot = SimNanomodem(1, channel, lambda: ROBOT_AT, clock.time)
    SimNanomodem(0, channel, lambda: SURFACE_AT, clock.time)
    robot.write(command)
    clock.run_until(6.0)
    out = robot.read_available()
    # 50 m / 1500 m/s / 31.25 us = 1066.67 -> 1067 ticks. Timed on this clock instead (round trip
    # minus the ack's air time, halved), the two deliveries 20 ms late each would add 30 m.
    want = b"#R000T01067\r\n"
    assert out.endswith(want), f"want {want!r}, got {out!r}"
    assert robot.errors_n == 0, "want a burst write accepted however late the loop runs"


# --- over a real pty, in real time ----------------------------------------------------------------


def test_a_pty_paces_replies_and_times_out_on_a_real_pause() -> None:
    async def main() -> tuple[float, bytes, bytes]:
        loop = asyncio.get_running_loop()
        _, robot, _ = modems(loop)
        bridge = open_pty_modem(robot, loop)
        host = os.open(bridge.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        got = bytearray()
        last_byte_s = 0.0

        def on_readable() -> None:
            nonlocal last_byte_s
            got.extend(os.read(host, 4096))
            last_byte_s = time.monotonic()

        async def until(n: int) -> bytes:
            while len(got) < n:
                await asyncio.sleep(0.001)
            out = bytes(got)
            got.clear()
            return out

        loop.add_reader(host, on_readable)
        try:
            t0 = time.monotonic()
            os.write(host, b"$?")
            status = await until(len(STATUS_12V))
            status_s = last_byte_s - t0
            # The longest command in one write is paced (74 ms), not timed out; then a "$" alone,
            # a pause of at least 10 ms after the line went quiet, and "?$?".
            os.write(host, b"$U00064" + bytes(64) + b"$")
            # The pause counts from the modem's own reading of the burst, not from this write:
            # the loop may read the pty late, and a late start would eat the pause.
            while len(robot.commands) < 2:
                await asyncio.sleep(0.001)
            await asyncio.sleep(0.01)
            os.write(host, b"?$?")
            out = await until(len(b"$U00064\r\nE\r\n" + STATUS_12V))
            await asyncio.sleep(0.05)
            return status_s, status, out + bytes(got)
        finally:
            loop.remove_reader(host)
            os.close(host)
            bridge.close()

    status_s, status, out = asyncio.run(asyncio.wait_for(main(), timeout=10.0))
    assert status == STATUS_12V, f"got {status!r}"
    # Never sooner than the line allows: 2 bytes in and 13 out, 15.6 ms (later on a busy machine).
    assert status_s >= 15 * BYTE_S, f"want the answer's last byte >= 15.6 ms on, got {status_s} s"
    want = b"$U00064\r\nE\r\n" + STATUS_12V
    assert out == want, f"want the burst accepted, E for the lone $, then $? answered: {out!r}"
