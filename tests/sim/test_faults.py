"""Fault injection: chips misbehave on the wire, the modem on its serial line, the water goes quiet,
the hull leaks and heats (hw_sim.faults, SimWorld.inject_fault, SimNanomodem.inject_fault).

The real drivers (our MS5837 over smbus2, adafruit_bno055, adafruit_sht31d, adafruit_motorkit and
the Nanomodem driver) run against a SimWorld on a fake clock; assertions are on what the drivers
get and on the chips' registers. Vendor sleeps advance the fake clock.
"""

from __future__ import annotations

import asyncio
import errno
import heapq
import itertools
import math
import struct
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass, field
from typing import Any, TypeVar

import adafruit_bno055
import adafruit_pca9685
import adafruit_sht31d
import numpy as np
import pytest
import serial
from adafruit_motorkit import MotorKit

from hw_sim.acoustic import AcousticChannel, AcousticPacket
from hw_sim.modem import SimNanomodem
from hw_sim.plant import Plant, PlantParams
from hw_sim.vtime import VirtualTimeLoop
from hw_sim.world import SimWorld
from zodiaq_fw.drivers.ms5837 import MS5837
from zodiaq_fw.drivers.nanomodem import Nanomodem
from zodiaq_fw.drivers.nanomodem_protocol import Received
from zodiaq_fw.errors import LinkError, SensorReadError, ZodiaqError

T = TypeVar("T")
ADDRESS = {"ms5837": 0x76, "bno055": 0x28, "sht31": 0x44, "hat0": 0x60, "hat1": 0x61, "hat2": 0x62}
G_MPS2 = 9.80665
PWM_TOL = 2.0 / 4096.0


@dataclass
class FakeClock:
    """Simulated seconds with a timer queue; also the vendor drivers' ``time`` module."""

    now_s: float = 0.0
    _queue: list[tuple[float, int, Callable[[], None]]] = field(default_factory=list)
    _order: itertools.count[int] = field(default_factory=itertools.count)

    def now(self) -> float:
        return self.now_s

    def schedule(self, at_s: float, callback: Callable[[], None]) -> None:
        heapq.heappush(self._queue, (at_s, next(self._order), callback))

    def advance(self, dt_s: float) -> None:
        """Move time on by ``dt_s``, running timers due on the way at their own times."""
        end_s = self.now_s + dt_s
        while self._queue and self._queue[0][0] <= end_s:
            at_s, _, callback = heapq.heappop(self._queue)
            self.now_s = max(self.now_s, at_s)
            callback()
        self.now_s = end_s

    def sleep(self, dt_s: float) -> None:
        self.advance(dt_s)

    def monotonic(self) -> float:
        return self.now_s


@dataclass
class Rig:
    """A SimWorld with the real drivers on its bus, initialised."""

    clock: FakeClock
    world: SimWorld
    depth: MS5837
    imu: Any  # adafruit_bno055.BNO055_I2C
    env: Any  # adafruit_sht31d.SHT31D
    kit: MotorKit  # the HAT at 0x61 (plant motors 5..8)


def _world(clock: FakeClock) -> SimWorld:
    channel = AcousticChannel(np.random.default_rng(0), clock.schedule, clock.now)
    return SimWorld(PlantParams(), clock.now, 1.0, 0.0, seed=1, channel=channel, modem_address=7)


@pytest.fixture
def rig(monkeypatch: pytest.MonkeyPatch) -> Rig:
    clock = FakeClock()
    for module in (adafruit_bno055, adafruit_sht31d, adafruit_pca9685):
        monkeypatch.setattr(module, "time", clock)
    world = _world(clock)
    depth = MS5837(world.bus)
    depth.reset()
    clock.advance(depth.RESET_TIME_S)
    depth.load_prom()
    imu = adafruit_bno055.BNO055_I2C(world.bus)
    imu.mode = adafruit_bno055.NDOF_MODE
    env = adafruit_sht31d.SHT31D(world.bus)
    kit = MotorKit(i2c=world.bus, address=0x61)
    return Rig(clock, world, depth, imu, env, kit)


def _errno_of(err: BaseException | None) -> int | None:
    """The errno of the OSError behind a driver's exception (following ``raise ... from``)."""
    while err is not None:
        if isinstance(err, OSError):
            return err.errno
        err = err.__cause__
    return None


def _d1_d2(rig: Rig) -> tuple[int, int]:
    depth, clock = rig.depth, rig.clock
    depth.start_pressure()
    clock.advance(depth.conversion_time_s)
    d1 = depth.read_adc()
    depth.start_temperature()
    clock.advance(depth.conversion_time_s)
    return d1, depth.read_adc()


def _register(rig: Rig, address: int, reg: int, n: int = 1) -> bytes:
    buf = bytearray(n)
    rig.world.bus.writeto_then_readfrom(address, bytes([reg]), buf)
    return bytes(buf)


def _imu_block(rig: Rig) -> tuple[int, ...]:
    """accel, mag, gyro, euler raw int16 from one burst read of 0x08..0x1F."""
    return struct.unpack("<12h", _register(rig, 0x28, 0x08, 24))


def _hat1_throttles(rig: Rig) -> list[float | None]:
    return rig.world.decoded_throttles()[4:8]


# --- names and times ------------------------------------------------------------------------------


def test_unknown_device_kind_or_time_is_value_error(rig: Rig) -> None:
    with pytest.raises(ValueError, match=r"fault device 'ms5838' is not one of ms5837, bno055"):
        rig.world.inject_fault("ms5838", "nack", 0.0, 1.0)
    for device in ("bno055", "modem"):
        with pytest.raises(ValueError, match=r"fault kind 'flaky' is not one of nack, stuck"):
            rig.world.inject_fault(device, "flaky", 0.0, 1.0)
    with pytest.raises(ValueError, match="duration >= 0"):
        rig.world.inject_fault("hat0", "gone", 0.0, -1.0)
    with pytest.raises(ValueError, match="finite"):
        rig.world.inject_fault("sht31", "reset", math.nan, 1.0)


# --- nack -----------------------------------------------------------------------------------------

DRIVER_CALLS: dict[str, Callable[[Rig], object]] = {
    "ms5837": lambda rig: rig.depth.start_pressure(),
    "bno055": lambda rig: rig.imu.acceleration,
    "sht31": lambda rig: rig.env.temperature,
    "hat1": lambda rig: setattr(rig.kit.motor1, "throttle", -0.5),
}


@pytest.mark.parametrize("device", sorted(DRIVER_CALLS))
def test_nack_is_eremoteio_from_the_driver_for_its_duration(rig: Rig, device: str) -> None:
    call = DRIVER_CALLS[device]
    t0 = rig.clock.now_s
    rig.world.inject_fault(device, "nack", t0 + 0.1, 1.0)
    call(rig)
    rig.clock.advance(0.2)
    with pytest.raises((OSError, ZodiaqError)) as info:
        call(rig)
    assert _errno_of(info.value) == errno.EREMOTEIO, f"want errno 121, got {info.value!r}"
    rig.clock.advance(1.0 - 0.1 + 1e-6)  # past t0 + 1.1
    call(rig)


def test_nack_hat_keeps_driving_its_motors(rig: Rig) -> None:
    rig.kit.motor1.throttle = 0.5
    rig.world.inject_fault("hat1", "nack", rig.clock.now_s, 1.0)
    with pytest.raises(OSError):
        rig.kit.motor1.throttle = -0.5
    got = _hat1_throttles(rig)[0]
    assert got is not None and abs(got - 0.5) < PWM_TOL, f"want 0.5 still driven, got {got}"
    assert 0x61 not in rig.world.bus.scan()


def test_overlapping_nacks_last_until_the_later_end(rig: Rig) -> None:
    t0 = rig.clock.now_s
    rig.world.inject_fault("sht31", "nack", t0 + 0.1, 1.0)
    rig.world.inject_fault("sht31", "nack", t0 + 0.6, 1.4)
    rig.clock.advance(1.5)
    with pytest.raises(OSError):
        _ = rig.env.temperature
    rig.clock.advance(0.5)
    assert 0.0 < rig.env.temperature < 60.0


# --- stuck ----------------------------------------------------------------------------------------


def test_stuck_ms5837_repeats_its_last_d1_and_d2_while_the_truth_moves(rig: Rig) -> None:
    d1_before, d2_before = _d1_d2(rig)
    t0 = rig.clock.now_s
    depth_before_m = rig.world.plant.depth_m
    rig.world.inject_fault("ms5837", "stuck", t0, 3.0)
    rig.world.plant.add_force((0.0, 0.0, -20.0), t0, 1.0)  # pushed down
    first = _d1_d2(rig)
    rig.clock.advance(1.5)
    second = _d1_d2(rig)
    moved_m = rig.world.plant.depth_m - depth_before_m
    assert moved_m > 0.1, f"want the truth to move, it moved {moved_m} m"
    assert first == second == (d1_before, d2_before), (
        f"want D1, D2 frozen at {(d1_before, d2_before)}, got {first} then {second}"
    )
    rig.clock.advance(1.5)
    d1_after, d2_after = _d1_d2(rig)
    pressure_pa, _ = rig.depth.compute(d1_after, d2_after)
    want_pa = rig.world.plant.pressure_pa
    assert abs(pressure_pa - want_pa) < 150.0, f"want {want_pa} Pa after, got {pressure_pa}"


def test_stuck_bno055_data_registers_freeze_mode_register_still_answers(rig: Rig) -> None:
    rig.clock.advance(0.05)
    before = rig.imu.acceleration
    rig.world.inject_fault("bno055", "stuck", rig.clock.now_s, 1.0)
    rig.world.plant.add_torque((0.0, 0.0, 0.5), rig.clock.now_s, 1.0)  # spun about z
    frozen = []
    for _ in range(3):
        rig.clock.advance(0.2)
        frozen.append((rig.imu.acceleration, rig.imu.gyro))
    assert rig.imu.mode == adafruit_bno055.NDOF_MODE
    assert all(f == frozen[0] for f in frozen) and frozen[0][0] == before, f"got {frozen}"
    assert abs(rig.world.plant.omega_body_radps[2]) > 0.05, "want the robot turning"
    rig.clock.advance(0.5)
    assert rig.imu.gyro != frozen[0][1], "want live data after the fault"


def test_stuck_sht31_repeats_its_last_measurement_with_a_valid_crc(rig: Rig) -> None:
    before = rig.env.temperature
    t0 = rig.clock.now_s
    rig.world.inject_fault("sht31", "stuck", t0, 120.0)
    rig.world.plant.add_heat(5.0, t0)
    rig.clock.advance(60.0)
    during = [rig.env.temperature for _ in range(3)]
    assert during == [before] * 3, f"want {before} C repeated, got {during}"
    rig.clock.advance(60.0)
    after = rig.env.temperature
    assert abs(after - (before + 10.0)) < 0.2, f"want ~{before + 10} C after the fault, got {after}"


def test_stuck_hat_acks_writes_but_keeps_registers_and_outputs(rig: Rig) -> None:
    rig.kit.motor1.throttle = 0.5
    led8 = _register(rig, 0x61, 0x06 + 4 * 9, 4)  # motor1's IN+ channel
    rig.world.inject_fault("hat1", "stuck", rig.clock.now_s, 1.0)
    rig.kit.motor1.throttle = -0.5  # ACKed
    got = _hat1_throttles(rig)[0]
    assert got is not None and abs(got - 0.5) < PWM_TOL, f"want 0.5 kept, got {got}"
    assert _register(rig, 0x61, 0x06 + 4 * 9, 4) == led8
    rig.clock.advance(1.0)
    rig.kit.motor1.throttle = -0.5
    got = _hat1_throttles(rig)[0]
    assert got is not None and abs(got + 0.5) < PWM_TOL, f"want -0.5 after the fault, got {got}"


# --- garbage --------------------------------------------------------------------------------------


def test_garbage_ms5837_adc_reads_random_24_bit_values(rig: Rig) -> None:
    d1_true, _ = _d1_d2(rig)
    rig.world.inject_fault("ms5837", "garbage", rig.clock.now_s, 10.0)
    values = []
    for _ in range(64):
        rig.depth.start_pressure()
        rig.clock.advance(rig.depth.conversion_time_s)
        try:
            values.append(rig.depth.read_adc())
        except SensorReadError:  # the driver refuses a 0
            values.append(0)
    assert 0 in values and 0xFFFFFF in values, f"want 0 and 0xFFFFFF among {values}"
    assert all(abs(v - d1_true) > 1000 for v in values), f"want none near {d1_true}: {values}"
    assert len(set(values)) > 32, f"want random values, got {values}"
    rig.clock.advance(10.0)
    d1_after, _ = _d1_d2(rig)
    assert abs(d1_after - d1_true) < 1000, f"want {d1_true} +- noise after, got {d1_after}"


def test_garbage_bno055_data_are_far_from_physics(rig: Rig) -> None:
    rig.world.inject_fault("bno055", "garbage", rig.clock.now_s, 1.0)
    for _ in range(20):
        rig.clock.advance(0.02)
        raw = _imu_block(rig)
        accel_mps2 = math.hypot(*raw[0:3]) / 100.0
        mag_ut = math.hypot(*raw[3:6]) / 16.0
        assert abs(accel_mps2 - G_MPS2) > 1.0, f"want |a| far from g, got {accel_mps2}"
        assert not 20.0 < mag_ut < 70.0, f"want |B| outside Earth's field, got {mag_ut}"
    rig.clock.advance(1.0)
    raw = _imu_block(rig)
    assert abs(math.hypot(*raw[0:3]) / 100.0 - G_MPS2) < 0.2, f"want g after, got {raw[0:3]}"


def test_garbage_sht31_fails_its_crc(rig: Rig) -> None:
    rig.world.inject_fault("sht31", "garbage", rig.clock.now_s, 1.0)
    for _ in range(20):
        with pytest.raises(RuntimeError, match="CRC"):
            _ = rig.env.relative_humidity
    rig.clock.advance(1.0)
    assert abs(rig.env.relative_humidity - 40.0) < 1.0


def test_garbage_hat_reads_random_writes_still_apply(rig: Rig) -> None:
    mode1 = _register(rig, 0x61, 0x00)[0]
    rig.world.inject_fault("hat1", "garbage", rig.clock.now_s, 1.0)
    reads = {_register(rig, 0x61, 0x00)[0] for _ in range(20)}
    assert len(reads) > 5, f"want random MODE1 reads, got {sorted(reads)}"
    rig.kit.motor1.throttle = 0.25
    got = _hat1_throttles(rig)[0]
    assert got is not None and abs(got - 0.25) < PWM_TOL, f"want the write applied, got {got}"
    rig.clock.advance(1.0)
    assert _register(rig, 0x61, 0x00)[0] == mode1 == 0x20


# --- gone -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", sorted(ADDRESS))
def test_gone_device_is_absent_from_the_scan_then_back(rig: Rig, device: str) -> None:
    address = ADDRESS[device]
    rig.world.inject_fault(device, "gone", rig.clock.now_s + 0.1, 2.0)
    assert address in rig.world.bus.scan()
    rig.clock.advance(0.2)
    assert address not in rig.world.bus.scan()
    rig.clock.advance(2.0 + 0.65)  # past the end and any boot time
    assert address in rig.world.bus.scan()


def test_gone_hat_motors_coast_from_the_instant_power_is_lost(rig: Rig) -> None:
    rig.kit.motor1.throttle = 0.6
    rig.clock.advance(3.0)
    rig.world.step()
    spinning_radps = rig.world.plant.motor_speed_radps[4]
    assert spinning_radps > 0.5 * 13.614, f"want motor 5 spinning, got {spinning_radps}"
    t_lost = rig.clock.now_s + 1.0
    rig.world.inject_fault("hat1", "gone", t_lost, 2.0)
    rig.clock.advance(1.0 + 0.3)  # no bus traffic: the edge is stepped through by the world
    rig.world.step()
    got_radps = rig.world.plant.motor_speed_radps[4]
    want_radps = spinning_radps * math.exp(-0.3 / 0.3)  # first-order spin-down, motor_lag_s
    assert abs(got_radps - want_radps) < 0.05 * want_radps, f"want {want_radps}, got {got_radps}"
    assert _hat1_throttles(rig) == [None] * 4
    rig.clock.advance(2.0)
    assert _register(rig, 0x61, 0x00)[0] == 0x11, "want MODE1 power-on 0x11 (sleep)"
    assert _register(rig, 0x61, 0xFE)[0] == 0x1E, "want PRE_SCALE power-on 0x1E"
    assert _hat1_throttles(rig) == [None] * 4


def test_gone_bno055_boots_after_power_returns_into_config_mode(rig: Rig) -> None:
    t0 = rig.clock.now_s
    rig.world.inject_fault("bno055", "gone", t0, 1.0)
    rig.clock.advance(1.0 + 0.3)  # power back 0.3 s ago: still booting
    with pytest.raises(OSError) as info:
        _ = rig.imu.mode
    assert info.value.errno == errno.EREMOTEIO
    rig.clock.advance(0.4)
    assert rig.imu.mode == adafruit_bno055.CONFIG_MODE
    assert rig.imu.acceleration == (None, None, None)  # the library: no data in CONFIG mode


# --- reset ----------------------------------------------------------------------------------------


def test_reset_hat_powers_on_asleep_with_its_motors_coasting(rig: Rig) -> None:
    rig.kit.motor1.throttle = 0.5
    rig.kit.motor4.throttle = -0.3
    rig.world.inject_fault("hat1", "reset", rig.clock.now_s, 0.05)
    rig.world.step()
    assert _hat1_throttles(rig) == [None] * 4
    with pytest.raises(OSError):
        rig.kit.motor1.throttle = 0.5
    rig.clock.advance(0.05)
    assert _register(rig, 0x61, 0x00)[0] == 0x11
    # Auto-increment is off at power-on: one register per read.
    off_h = [_register(rig, 0x61, 0x06 + 4 * ch + 3)[0] for ch in range(16)]
    assert off_h == [0x10] * 16, f"want every channel full off, got {off_h}"
    rig.kit.motor1.throttle = 0.5  # the old MotorKit, not re-initialised: the chip sleeps
    assert _hat1_throttles(rig)[0] is None
    fresh = MotorKit(i2c=rig.world.bus, address=0x61)
    fresh.motor1.throttle = 0.5
    got = _hat1_throttles(rig)[0]
    assert got is not None and abs(got - 0.5) < PWM_TOL, f"want 0.5 after re-init, got {got}"


def test_reset_bno055_nacks_through_its_boot_and_loses_calibration(rig: Rig) -> None:
    rig.clock.advance(10.0)
    assert rig.imu.calibration_status == (3, 3, 3, 3)
    t0 = rig.clock.now_s
    rig.world.inject_fault("bno055", "reset", t0, 0.1)  # shorter than its 650 ms boot
    rig.clock.advance(0.5)
    with pytest.raises(OSError):
        _ = rig.imu.mode
    rig.clock.advance(0.2)
    assert rig.imu.mode == adafruit_bno055.CONFIG_MODE
    assert rig.imu.calibration_status == (0, 0, 0, 0)


def test_reset_ms5837_loses_its_conversion_keeps_its_prom(rig: Rig) -> None:
    rig.depth.start_pressure()
    rig.world.inject_fault("ms5837", "reset", rig.clock.now_s + 1e-3, 0.0)
    rig.clock.advance(2e-3)
    with pytest.raises(SensorReadError) as info:
        rig.depth.read_adc()
    assert _errno_of(info.value) == errno.EREMOTEIO, "want NACK during the 2.8 ms reset"
    rig.clock.advance(3e-3)
    with pytest.raises(SensorReadError, match="ADC read 0"):
        rig.depth.read_adc()
    rig.depth.load_prom()
    d1, d2 = _d1_d2(rig)
    pressure_pa, _ = rig.depth.compute(d1, d2)
    assert abs(pressure_pa - rig.world.plant.pressure_pa) < 150.0


def test_reset_sht31_sets_the_reset_detected_status_bit(rig: Rig) -> None:
    rig.world.bus.writeto(0x44, bytes([0x30, 0x41]))  # clear status
    assert not rig.env.status & (1 << 4)
    rig.world.inject_fault("sht31", "reset", rig.clock.now_s, 0.01)
    with pytest.raises(OSError):
        _ = rig.env.status
    rig.clock.advance(0.01)
    assert rig.env.status & (1 << 4), "want 'reset detected' after the brown-out"


# --- plant: leak and heat -------------------------------------------------------------------------


def test_leak_and_heat_ramp_from_their_start_and_humidity_caps_at_100() -> None:
    plant = Plant(PlantParams(hull_temp_c=30.0, hull_rh_pct=40.0), depth_m=1.0, heading_deg=0.0)
    plant.add_leak(6.0, 10.0)
    plant.add_leak(3.0, 70.0)
    plant.add_heat(1.5, 20.0)
    plant.advance_to(10.0)
    assert (plant.hull_rh_pct, plant.hull_temp_c) == (40.0, 30.0)
    plant.advance_to(70.0)
    assert plant.hull_rh_pct == pytest.approx(46.0) and plant.hull_temp_c == pytest.approx(31.25)
    plant.advance_to(130.0)
    assert plant.hull_rh_pct == pytest.approx(55.0) and plant.hull_temp_c == pytest.approx(32.75)
    plant.advance_to(1000.0)
    assert plant.hull_rh_pct == 100.0
    with pytest.raises(ValueError, match="finite and >= 0"):
        plant.add_leak(-1.0, 0.0)
    with pytest.raises(ValueError, match="finite and >= 0"):
        plant.add_heat(1.0, math.inf)


def test_leak_is_what_the_sht31_reads(rig: Rig) -> None:
    before = rig.env.relative_humidity
    rig.world.plant.add_leak(10.0, rig.clock.now_s + 1.0)
    rig.clock.advance(31.0)
    after = rig.env.relative_humidity
    assert abs(after - before - 5.0) < 0.5, f"want +5 %RH after 30 s at 10 %/min, got {after}"


# --- acoustic channel: silence --------------------------------------------------------------------


class Ear:
    """A bare transducer that notes what it hears."""

    def __init__(self, address: int, position_m: tuple[float, float, float]) -> None:
        self.address = address
        self._position = np.array(position_m)
        self.heard: list[bytes] = []

    def position(self) -> np.ndarray:
        return self._position

    def on_packet(self, packet: AcousticPacket, corrupted_n: int) -> None:
        self.heard.append(packet.payload)


def test_silence_loses_packets_in_the_water_during_the_window_only() -> None:
    clock = FakeClock()
    channel = AcousticChannel(np.random.default_rng(0), clock.schedule, clock.now)
    sender, ear = Ear(1, (0.0, 0.0, 0.0)), Ear(2, (150.0, 0.0, 0.0))  # 0.1 s of propagation
    channel.attach(sender)
    channel.attach(ear)
    channel.add_silence(10.0, 5.0)
    # (send at, payload): 2-byte packets are in the water 0.33 s + 0.1 s from their send time.
    for at_s, payload in ((5.0, b"ok"), (9.7, b"l1"), (12.0, b"l2"), (14.5, b"l3"), (15.0, b"o2")):
        clock.advance(at_s - clock.now_s)
        channel.transmit(sender, AcousticPacket("broadcast", 1, None, payload))
    clock.advance(5.0)
    assert ear.heard == [b"ok", b"o2"], f"want only the packets outside the window, got {ear.heard}"
    assert channel.stats.lost == 3


# --- modem ----------------------------------------------------------------------------------------

ROBOT_AT = np.array([0.0, 0.0, -1.0])
SURFACE_AT = np.array([30.0, 40.0, -1.0])


def run(main: Callable[[], Awaitable[T]]) -> T:
    loop = VirtualTimeLoop()
    try:
        return loop.run_until_complete(asyncio.wait_for(main(), timeout=600.0))
    finally:
        loop.close()


@dataclass
class Link:
    loop: asyncio.AbstractEventLoop
    channel: AcousticChannel
    robot_modem: SimNanomodem
    robot: Nanomodem
    surface: Nanomodem


@asynccontextmanager
async def link() -> AsyncIterator[Link]:
    """Robot modem 7 and surface modem 0, 50 m apart, each under the Nanomodem driver."""
    loop = asyncio.get_running_loop()
    channel = AcousticChannel(np.random.default_rng(3), loop.call_at, loop.time)
    robot_modem = SimNanomodem(
        7, channel, lambda: ROBOT_AT, loop.time, rng=np.random.default_rng(4)
    )
    surface_modem = SimNanomodem(0, channel, lambda: SURFACE_AT, loop.time)
    robot, surface = Nanomodem(robot_modem), Nanomodem(surface_modem)
    await robot.open()
    await surface.open()
    try:
        yield Link(loop, channel, robot_modem, robot, surface)
    finally:
        await robot.close()
        await surface.close()


def test_modem_nack_answers_every_command_e() -> None:
    async def main() -> None:
        async with link() as ln:
            t0 = ln.loop.time()
            ln.robot_modem.inject_fault("nack", t0 + 1.0, 2.0)
            assert (await ln.robot.status()).address == 7
            await asyncio.sleep(1.5)
            with pytest.raises(LinkError, match="answered E"):
                await ln.robot.status()
            with pytest.raises(LinkError, match="answered E"):
                await ln.robot.broadcast(b"hello")
            await asyncio.sleep(2.0)
            assert (await ln.robot.status()).address == 7

    run(main)


def test_modem_stuck_swallows_commands_and_hears_nothing() -> None:
    async def main() -> None:
        async with link() as ln:
            t0 = ln.loop.time()
            ln.robot_modem.inject_fault("stuck", t0, 10.0)
            with pytest.raises(LinkError, match="no answer"):
                await ln.robot.status()
            assert await ln.surface.unicast_ack(7, b"anyone?") is None, "want #TO: no ack"
            assert ln.robot.received().empty(), "want nothing printed by a stuck modem"
            await asyncio.sleep(10.0 - (ln.loop.time() - t0) + 1e-6)  # past the window
            assert (await ln.robot.status()).address == 7
            range_m = await ln.surface.unicast_ack(7, b"back?")
            assert range_m is not None and abs(range_m - 50.0) < 0.05, f"got {range_m}"
            got = ln.robot.received().get_nowait()
            assert got == Received("unicast", None, b"back?"), f"got {got!r}"

    run(main)


def test_modem_garbage_interleaves_random_bytes_into_its_output() -> None:
    clock = FakeClock()
    channel = AcousticChannel(np.random.default_rng(0), clock.schedule, clock.now)
    modem = SimNanomodem(7, channel, lambda: ROBOT_AT, clock.now, rng=np.random.default_rng(4))
    modem.write(b"$?")
    clock.advance(0.1)  # the serial line takes its time: 2 bytes in, 15 out at 9600 Bd
    clean = modem.read_available()
    modem.inject_fault("garbage", clock.now_s, 1.0)
    outputs = []
    for _ in range(5):
        modem.write(b"$?")
        clock.advance(0.1)
        outputs.append(modem.read_available())
    for out in outputs:
        rest = iter(out)
        assert all(byte in rest for byte in clean), f"want {clean!r} inside {out!r}"
    assert sum(len(out) - len(clean) for out in outputs) >= 5, f"want extra bytes in {outputs}"
    clock.advance(1.0)
    modem.write(b"$?")
    clock.advance(0.1)
    assert modem.read_available() == clean


def test_modem_garbage_through_the_driver_then_clean() -> None:
    async def main() -> None:
        async with link() as ln:
            want = await ln.robot.status()
            ln.robot_modem.inject_fault("garbage", ln.loop.time(), 30.0)
            results: list[object] = []
            for _ in range(10):
                try:
                    results.append(await ln.robot.status())
                except LinkError as err:
                    results.append(err)
            assert any(r != want for r in results), f"want garbled answers, got {results}"
            await asyncio.sleep(30.0)
            assert await ln.robot.status() == want

    run(main)


def test_modem_gone_is_a_vanished_serial_device_then_back() -> None:
    async def main() -> None:
        async with link() as ln:
            t0 = ln.loop.time()
            ln.robot_modem.inject_fault("gone", t0 + 1.0, 10.0)
            assert (await ln.robot.status()).address == 7
            await asyncio.sleep(2.0)
            with pytest.raises(serial.SerialException):
                ln.robot_modem.read_available()
            # The driver's stream poll has already seen the device vanish (link down), or the
            # write finds out.
            with pytest.raises(LinkError, match="link down|write failed"):
                await ln.robot.status()
            assert not ln.robot.up
            await asyncio.sleep(5.0)
            assert not ln.robot.up, "want the reopen to fail while the device is gone"
            await asyncio.sleep(11.0 - (ln.loop.time() - t0))
            await asyncio.wait_for(ln.robot.wait_up(), 1.5)
            assert (await ln.robot.status()).address == 7

    run(main)


def test_modem_reset_drops_the_packet_in_the_water_and_goes_quiet() -> None:
    async def main() -> None:
        async with link() as ln:
            t0 = ln.loop.time()
            ln.robot_modem.inject_fault("reset", t0 + 0.5, 2.0)
            await ln.robot.broadcast(bytes(64))  # 1.105 s in the water: cut at 0.5 s
            with pytest.raises(LinkError, match="no answer"):
                await ln.robot.status()
            await asyncio.sleep(2.5 - (ln.loop.time() - t0))
            assert ln.surface.received().empty(), "want the cut packet lost"
            assert (await ln.robot.status()).address == 7, "want the address kept"
            await ln.robot.broadcast(b"again")
            got = await asyncio.wait_for(ln.surface.received().get(), 1.0)
            assert got == Received("broadcast", 7, b"again"), f"got {got!r}"

    run(main)


def test_world_modem_fault_reaches_the_robot_modem(rig: Rig) -> None:
    rig.world.inject_fault("modem", "gone", rig.clock.now_s, 1.0)
    with pytest.raises(serial.SerialException):
        rig.world.modem.write(b"$?")
