"""The Nanomodem driver on an in-process SimNanomodem that vanishes (``gone``) or reboots.

Both modems are driven through the ByteStream path in virtual time (hw_sim.vtime). With nothing
written, the driver must notice by itself that the serial device has vanished, as a real port's
reader thread does, and be back about as soon as the device is; a reboot leaves the port (and so
the link) up. Every run checks that nothing reached the loop's exception handler: no exception in
a callback, no 'Future exception was never retrieved'.
"""

import asyncio
import gc
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import pytest

from hw_sim.acoustic import AcousticChannel
from hw_sim.modem import SimNanomodem
from hw_sim.vtime import VirtualTimeLoop
from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.drivers.nanomodem_protocol import Received
from zodiaq_fw.errors import LinkError

T = TypeVar("T")
ROBOT, SURFACE = 1, 0
FAULT_S = 5.0
"""How long the device is gone / the modem reboots, s."""
SAMPLE_S = 0.005
"""Resolution of the recorded link state, s (a change is seen up to this late)."""
NOTICE_S = 0.2
"""Want a vanished device noticed within this of the fault's start, s (the driver's stream poll)."""
BACK_S = 1.0
"""Want the link up within this of the device's return, s (the driver's reopen interval)."""


def run(main: Callable[[], Awaitable[T]]) -> tuple[T, list[str]]:
    """``main()`` on a virtual-time loop; its result and what reached the loop's handler."""
    loop = VirtualTimeLoop()
    reported: list[str] = []

    def handler(_: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        reported.append(f"{context['message']}: {context.get('exception')!r}")

    loop.set_exception_handler(handler)
    try:
        result = loop.run_until_complete(asyncio.wait_for(main(), timeout=600.0))
        gc.collect()  # a never-retrieved future exception is reported when the future dies
        return result, reported
    finally:
        loop.close()


@dataclass
class Rig:
    loop: asyncio.AbstractEventLoop
    robot_modem: SimNanomodem
    robot: Nanomodem
    surface: Nanomodem


@asynccontextmanager
async def rig() -> AsyncIterator[Rig]:
    """Robot modem 1 and surface modem 0, 50 m apart, both on the driver's in-process stream."""
    loop = asyncio.get_running_loop()
    channel = AcousticChannel(np.random.default_rng(5), loop.call_at, loop.time)
    robot_at, surface_at = np.array([0.0, 0.0, -1.0]), np.array([30.0, 40.0, -1.0])
    robot_modem = SimNanomodem(ROBOT, channel, lambda: robot_at, loop.time)
    surface_modem = SimNanomodem(SURFACE, channel, lambda: surface_at, loop.time)
    robot, surface = Nanomodem(robot_modem), Nanomodem(surface_modem)
    await robot.open()
    await surface.open()
    try:
        yield Rig(loop, robot_modem, robot, surface)
    finally:
        await robot.close()
        await surface.close()


async def record_up(modem: Nanomodem, until_s: float) -> list[tuple[float, bool]]:
    """(loop time, up) now and at each change of ``modem.up`` until ``until_s``; writes nothing."""
    loop = asyncio.get_running_loop()
    changes = [(loop.time(), modem.up)]
    while loop.time() < until_s:
        await asyncio.sleep(SAMPLE_S)
        if modem.up != changes[-1][1]:
            changes.append((loop.time(), modem.up))
    return changes


async def next_received(modem: Nanomodem) -> Received | None:
    """The next packet heard within 2 s (a unicast's air time and 50 m of water), else None."""
    try:
        return await asyncio.wait_for(modem.received().get(), 2.0)
    except TimeoutError:
        return None


def test_vanished_device_is_noticed_unprompted_and_back_within_1_s() -> None:
    async def main() -> tuple[float, list[tuple[float, bool]], Received | None]:
        async with rig() as r:
            assert (await r.robot.status()).address == ROBOT
            t_fault = r.loop.time() + 1.0
            r.robot_modem.inject_fault("gone", t_fault, FAULT_S)
            changes = await record_up(r.robot, t_fault + FAULT_S + BACK_S + 0.5)
            await r.surface.unicast(ROBOT, b"back?")
            got = await next_received(r.robot)
            assert r.robot.received().empty(), "want nothing else received"
            return t_fault, changes, got

    (t_fault, changes, got), reported = run(main)
    assert [up for _, up in changes] == [True, False, True], f"want up, down, up; got {changes}"
    lost_s = changes[1][0] - t_fault
    back_s = changes[2][0] - (t_fault + FAULT_S)
    assert 0.0 <= lost_s <= NOTICE_S + SAMPLE_S, f"want down <= {NOTICE_S} s in, got {lost_s} s"
    assert 0.0 <= back_s <= BACK_S + SAMPLE_S, f"want up <= {BACK_S} s after return, got {back_s}"
    assert got == Received("unicast", None, b"back?"), f"got {got!r}"
    assert reported == [], f"want nothing reported to the loop, got {reported}"


def test_writing_into_the_vanished_device_fails_cleanly_and_recovers() -> None:
    async def main() -> float:
        async with rig() as r:
            t_fault = r.loop.time()
            r.robot_modem.inject_fault("gone", t_fault, FAULT_S)
            # A ranged command registers two waiters (ack and result) before its write fails.
            with pytest.raises(LinkError, match="write failed"):
                await r.robot.ping(SURFACE)
            assert not r.robot.up, "want the link down after the failed write"
            await asyncio.wait_for(r.robot.wait_up(), FAULT_S + BACK_S)
            back_s = r.loop.time() - (t_fault + FAULT_S)
            range_m = await r.robot.ping(SURFACE)
            assert range_m is not None and abs(range_m - 50.0) < 0.05, f"got {range_m}"
            return back_s

    back_s, reported = run(main)
    assert 0.0 <= back_s <= BACK_S, f"want up <= {BACK_S} s after return, got {back_s} s"
    assert reported == [], f"want nothing reported to the loop, got {reported}"


def test_modem_reboot_keeps_the_link_up_and_hears_again_after() -> None:
    async def main() -> tuple[list[tuple[float, bool]], Received | None, bool, int]:
        async with rig() as r:
            assert (await r.robot.status()).address == ROBOT
            t_fault = r.loop.time() + 1.0
            r.robot_modem.inject_fault("reset", t_fault, FAULT_S)
            watch = asyncio.create_task(record_up(r.robot, t_fault + FAULT_S + 1.0))
            await asyncio.sleep(t_fault + 0.5 - r.loop.time())
            with pytest.raises(LinkError, match="no answer"):
                await r.robot.status()
            await r.surface.unicast(ROBOT, b"deaf")
            await asyncio.sleep(t_fault + FAULT_S - r.loop.time())
            await r.surface.unicast(ROBOT, b"back?")
            got = await next_received(r.robot)
            address = (await r.robot.status()).address
            return await watch, got, r.robot.received().empty(), address

    (changes, got, drained, address), reported = run(main)
    assert [up for _, up in changes] == [True], f"want the port up throughout, got {changes}"
    assert got == Received("unicast", None, b"back?"), f"want only the later packet, got {got!r}"
    assert drained, "want nothing else heard"
    assert address == ROBOT, f"want the address kept over a reboot, got {address}"
    assert reported == [], f"want nothing reported to the loop, got {reported}"
