"""The zodiaq_fw drivers, vendor libraries included, against the hw_sim chips on a SimI2CBus.

Assertions are made on the chip side where there is one (decoded PCA9685 throttles, bus
counters). Vendor time.sleep calls advance a fake clock that the simulated chips also read, so
reset and conversion times are honoured without waiting.
"""

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Literal

import adafruit_bno055
import adafruit_pca9685
import adafruit_sht31d
import pytest

from hw_sim.chips.bno055 import ImuTruth, SimBNO055
from hw_sim.chips.ms5837 import SimMS5837
from hw_sim.chips.pca9685 import SimPCA9685
from hw_sim.chips.sht31 import SimSHT31
from hw_sim.i2c_bus import SimI2CBus
from zodiaq_fw.control.depth_zero import DepthZero
from zodiaq_fw.control.estimation import Estimator, EstimatorParams
from zodiaq_fw.drivers.bno055 import BNO055Imu
from zodiaq_fw.drivers.motors import WRITERS, MotorBank, default_wiring
from zodiaq_fw.drivers.ms5837 import MS5837
from zodiaq_fw.drivers.sht31 import MEASURE_S, SHT31Env, crc8
from zodiaq_fw.errors import ActuatorWriteError, DeviceNotFoundError, SensorReadError

PWM_STEP = 1.0 / 4096.0  # the PCA9685's 12-bit resolution


@dataclass
class FakeClock:
    """Simulated seconds; ``sleep`` stands for a blocking wait of that length."""

    now_s: float = 0.0

    def now(self) -> float:
        return self.now_s

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s


@dataclass
class FakeTime:
    """Stand-in for the ``time`` module inside a vendor driver: sleeps move the fake clock."""

    clock: FakeClock
    slept_s: list[float] = field(default_factory=list)

    def sleep(self, seconds: float) -> None:
        self.slept_s.append(seconds)
        self.clock.advance(seconds)

    def monotonic(self) -> float:
        return self.clock.now_s

    def time(self) -> float:
        return self.clock.now_s


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Iterator[FakeClock]:
    fake_clock = FakeClock()
    for module in (adafruit_bno055, adafruit_sht31d, adafruit_pca9685):
        monkeypatch.setattr(module, "time", FakeTime(fake_clock))
    yield fake_clock


@pytest.fixture
def bus() -> SimI2CBus:
    return SimI2CBus(name="i2c-1")


# --- MS5837 ------------------------------------------------------------------------------------


def _ms5837_init(sensor: MS5837, clock: FakeClock) -> None:
    sensor.reset()
    clock.advance(sensor.RESET_TIME_S)
    sensor.load_prom()


def _ms5837_sample(sensor: MS5837, clock: FakeClock) -> tuple[float, float]:
    sensor.start_pressure()
    clock.advance(sensor.conversion_time_s)
    d1 = sensor.read_adc()
    sensor.start_temperature()
    clock.advance(sensor.conversion_time_s)
    d2 = sensor.read_adc()
    return sensor.compute(d1, d2)


@pytest.mark.parametrize("model", ["30BA", "02BA"])
@pytest.mark.parametrize("osr", [256, 4096, 8192])
@pytest.mark.parametrize("truth", [(101_325.0, 21.0), (111_100.0, 8.0), (180_000.0, 31.5)])
def test_ms5837_round_trip_within_a_few_pa(
    bus: SimI2CBus,
    clock: FakeClock,
    model: Literal["30BA", "02BA"],
    osr: int,
    truth: tuple[float, float],
) -> None:
    bus.attach(SimMS5837(read_truth=lambda: truth, now_s=clock.now, model=model))
    sensor = MS5837(bus, model=model, osr=osr)
    _ms5837_init(sensor, clock)
    pressure_pa, temperature_c = _ms5837_sample(sensor, clock)
    assert abs(pressure_pa - truth[0]) < 3.0, f"want {truth[0]} Pa, got {pressure_pa}"
    assert abs(temperature_c - truth[1]) < 0.01, f"want {truth[1]} C, got {temperature_c}"


def test_ms5837_depth_after_zeroing(bus: SimI2CBus, clock: FakeClock) -> None:
    truth = [(101_000.0, 15.0)]
    bus.attach(SimMS5837(read_truth=lambda: truth[0], now_s=clock.now))
    sensor = MS5837(bus)
    _ms5837_init(sensor, clock)
    surface_pa, _ = _ms5837_sample(sensor, clock)
    estimator = Estimator(
        EstimatorParams(
            accel_noise_mps2=0.001,
            bias_walk_mps2=0.001,
            depth_noise_m=0.002,
            mag_gain=0.1,
            water_pa_per_m=997.0 * 9.80665,
            max_depth_m=2.5,
            fresh_s=1.0,
        )
    )
    estimator.set_zero(DepthZero(surface_pa, None))
    truth[0] = (101_000.0 + 997.0 * 9.80665 * 1.5, 15.0)
    pressure_pa, _ = _ms5837_sample(sensor, clock)
    depth_m = estimator.depth_of(pressure_pa)
    assert abs(depth_m - 1.5) < 0.001, f"want 1.5 m, got {depth_m}"


def test_ms5837_corrupt_prom_is_refused(bus: SimI2CBus, clock: FakeClock) -> None:
    chip = SimMS5837(read_truth=lambda: (101_325.0, 20.0), now_s=clock.now)
    chip.corrupt_prom = True
    bus.attach(chip)
    sensor = MS5837(bus)
    sensor.reset()
    clock.advance(sensor.RESET_TIME_S)
    want = r"^MS5837 @0x76 on i2c-1: PROM CRC mismatch 0x. != 0x.$"
    with pytest.raises(SensorReadError, match=want):
        sensor.load_prom()
    assert sensor.prom is None


def test_ms5837_model_mismatch_is_refused(bus: SimI2CBus, clock: FakeClock) -> None:
    bus.attach(SimMS5837(read_truth=lambda: (101_325.0, 20.0), now_s=clock.now, model="02BA"))
    sensor = MS5837(bus, model="30BA")
    sensor.reset()
    clock.advance(sensor.RESET_TIME_S)
    with pytest.raises(SensorReadError, match=r"version 0x00 is a 02BA, configured model is 30BA"):
        sensor.load_prom()


def test_ms5837_absent_is_device_not_found(bus: SimI2CBus) -> None:
    sensor = MS5837(bus)
    with pytest.raises(DeviceNotFoundError, match=r"^MS5837 @0x76 on i2c-1: no answer"):
        sensor.reset()


def test_ms5837_adc_read_before_conversion_end_is_sensor_read_error(
    bus: SimI2CBus, clock: FakeClock
) -> None:
    bus.attach(SimMS5837(read_truth=lambda: (101_325.0, 20.0), now_s=clock.now))
    sensor = MS5837(bus, osr=8192)
    _ms5837_init(sensor, clock)
    sensor.start_pressure()
    clock.advance(sensor.conversion_time_s / 2)
    with pytest.raises(SensorReadError, match=r"MS5837 @0x76 on i2c-1: ADC read 0"):
        sensor.read_adc()


def test_ms5837_second_adc_read_is_sensor_read_error(bus: SimI2CBus, clock: FakeClock) -> None:
    bus.attach(SimMS5837(read_truth=lambda: (101_325.0, 20.0), now_s=clock.now))
    sensor = MS5837(bus)
    _ms5837_init(sensor, clock)
    sensor.start_temperature()
    clock.advance(sensor.conversion_time_s)
    assert sensor.read_adc() > 0
    with pytest.raises(SensorReadError, match="ADC read 0"):
        sensor.read_adc()


def test_ms5837_prom_read_before_reset_time_is_sensor_read_error(
    bus: SimI2CBus, clock: FakeClock
) -> None:
    bus.attach(SimMS5837(read_truth=lambda: (101_325.0, 20.0), now_s=clock.now))
    sensor = MS5837(bus)
    sensor.reset()
    with pytest.raises(SensorReadError, match=r"MS5837 @0x76 on i2c-1: PROM read failed"):
        sensor.load_prom()


# --- BNO055 ------------------------------------------------------------------------------------

TRUTH_IMU = ImuTruth(
    accel_body_mps2=(0.52, -1.25, 9.66),
    gyro_body_radps=(0.1, -0.25, 0.5),
    mag_body_ut=(21.0, -4.5, -38.0),
    # 30 deg yaw about +z (ENU, from east): compass heading 60 deg, level.
    quat_wxyz=(math.cos(math.radians(15.0)), 0.0, 0.0, math.sin(math.radians(15.0))),
    temperature_c=18.0,
)


def _assert_close(got: tuple[float, ...], want: tuple[float, ...], tol: float, what: str) -> None:
    assert all(abs(g - w) <= tol for g, w in zip(got, want, strict=True)), (
        f"{what}: want {want}, got {got}"
    )


@pytest.mark.parametrize("mode", ["amg", "ndof"])
def test_bno055_burst_read_matches_truth(bus: SimI2CBus, clock: FakeClock, mode: str) -> None:
    bus.attach(SimBNO055(read_truth=lambda: TRUTH_IMU, now_s=clock.now))
    imu = BNO055Imu(bus, mode=mode)
    assert 0.7 <= clock.now_s < 1.0, f"want the ~0.8 s init on the fake clock, got {clock.now_s}"
    bus.reset_stats()
    reading = imu.read()
    stats = bus.stats[0x28]
    want_read = 18 if mode == "amg" else 20  # accel, mag, gyro (+ the fused heading)
    assert (stats.transactions, stats.bytes_written, stats.bytes_read) == (1, 1, want_read)
    _assert_close(reading.accel_mps2, tuple(TRUTH_IMU.accel_body_mps2), 0.005, "accel")
    _assert_close(reading.mag_ut, tuple(TRUTH_IMU.mag_body_ut), 1 / 32, "mag")
    gyro_tol_radps = math.radians(1 / 32)
    _assert_close(reading.gyro_radps, tuple(TRUTH_IMU.gyro_body_radps), gyro_tol_radps, "gyro")
    if mode == "amg":
        assert reading.fusion_heading_deg is None
    else:
        assert reading.fusion_heading_deg == pytest.approx(60.0, abs=1 / 16)


def test_bno055_burst_read_equals_the_library_properties(bus: SimI2CBus, clock: FakeClock) -> None:
    bus.attach(SimBNO055(read_truth=lambda: TRUTH_IMU, now_s=clock.now))
    imu = BNO055Imu(bus, mode="ndof")
    library = adafruit_bno055.BNO055_I2C(bus)  # re-inits the same chip and leaves it in NDOF
    reading = imu.read()  # same 10 ms sample slot as the property reads below
    _assert_close(reading.accel_mps2, library.acceleration, 1e-9, "accel")
    _assert_close(reading.mag_ut, library.magnetic, 1e-9, "mag")
    _assert_close(reading.gyro_radps, library.gyro, 1e-9, "gyro")
    assert reading.fusion_heading_deg == pytest.approx(library.euler[0], abs=1e-9)


def test_bno055_calibration_status(bus: SimI2CBus, clock: FakeClock) -> None:
    chip = SimBNO055(read_truth=lambda: TRUTH_IMU, now_s=clock.now, calibration_time_s=3.0)
    bus.attach(chip)
    imu = BNO055Imu(bus, mode="ndof")
    clock.advance(10.0)
    assert imu.calibration_status() == (3, 3, 3, 3)
    assert chip.calibration_levels() == (3, 3, 3, 3)


def test_bno055_absent_is_device_not_found(bus: SimI2CBus, clock: FakeClock) -> None:
    with pytest.raises(DeviceNotFoundError, match=r"^BNO055 @0x28 on i2c-1: no answer$"):
        BNO055Imu(bus)


def test_bno055_wrong_chip_id_names_the_id(bus: SimI2CBus, clock: FakeClock) -> None:
    bus.attach(SimPCA9685(now_s=clock.now, address=0x28))  # MODE1 power-on value 0x11 at reg 0
    want = r"BNO055 @0x28 on i2c-1: chip id 0x11, want 0xa0"
    with pytest.raises(DeviceNotFoundError, match=want):
        BNO055Imu(bus)


def test_bno055_read_error_is_sensor_read_error(bus: SimI2CBus, clock: FakeClock) -> None:
    bus.attach(SimBNO055(read_truth=lambda: TRUTH_IMU, now_s=clock.now))
    imu = BNO055Imu(bus)
    bus.detach(0x28)
    with pytest.raises(SensorReadError, match=r"^BNO055 @0x28 on i2c-1: data read failed"):
        imu.read()
    with pytest.raises(SensorReadError, match=r"^BNO055 @0x28 on i2c-1: CALIB_STAT read failed"):
        imu.calibration_status()


def test_bno055_chip_reset_behind_our_back_is_refused(bus: SimI2CBus, clock: FakeClock) -> None:
    bus.attach(SimBNO055(read_truth=lambda: TRUTH_IMU, now_s=clock.now))
    imu = BNO055Imu(bus)
    bus.writeto(0x28, bytes([0x3F, 0x20]))  # SYS_TRIGGER reset: the chip reboots into CONFIG mode
    clock.advance(1.0)
    with pytest.raises(SensorReadError, match="all-zero data"):
        imu.read()


# --- SHT31 -------------------------------------------------------------------------------------


def measure(env: SHT31Env, clock: FakeClock) -> tuple[float, float]:
    """One measurement as hal.EnvSensor makes it: command, the loop's wait, the result."""
    env.start()
    clock.advance(MEASURE_S)
    return env.collect()


def test_sht31_read_matches_truth(bus: SimI2CBus, clock: FakeClock) -> None:
    bus.attach(SimSHT31(read_truth=lambda: (23.4, 61.7), now_s=clock.now, rng=None))
    env = SHT31Env(bus)
    bus.reset_stats()
    temp_c, rh_pct = measure(env, clock)
    assert abs(temp_c - 23.4) < 0.003, f"want 23.4 C, got {temp_c}"
    assert abs(rh_pct - 61.7) < 0.002, f"want 61.7 %, got {rh_pct}"
    stats = bus.stats[0x44]
    # The documented cost: one single-shot measurement (command + 6-byte read) for both values.
    assert (stats.transactions, stats.bytes_written, stats.bytes_read) == (2, 2, 6)


def test_sht31_collected_too_early_is_a_read_error_and_the_next_measurement_works(
    bus: SimI2CBus, clock: FakeClock
) -> None:
    bus.attach(SimSHT31(read_truth=lambda: (23.4, 61.7), now_s=clock.now, rng=None))
    env = SHT31Env(bus)
    env.start()
    clock.advance(MEASURE_S / 2)
    with pytest.raises(SensorReadError, match=r"^SHT31 @0x44 on i2c-1: measurement read failed"):
        env.collect()
    clock.advance(MEASURE_S)
    assert measure(env, clock)[0] == pytest.approx(23.4, abs=0.003)


def test_sht31_crc_mismatch_is_sensor_read_error(bus: SimI2CBus, clock: FakeClock) -> None:
    chip = SimSHT31(read_truth=lambda: (23.4, 61.7), now_s=clock.now, rng=None)
    bus.attach(chip)
    env = SHT31Env(bus)
    chip.corrupt_crc = True
    with pytest.raises(SensorReadError, match=r"^SHT31 @0x44 on i2c-1: CRC mismatch"):
        measure(env, clock)


def test_sht31_bus_error_is_sensor_read_error(bus: SimI2CBus, clock: FakeClock) -> None:
    bus.attach(SimSHT31(read_truth=lambda: (23.4, 61.7), now_s=clock.now, rng=None))
    env = SHT31Env(bus)
    bus.detach(0x44)
    with pytest.raises(SensorReadError, match=r"^SHT31 @0x44 on i2c-1: measurement command"):
        measure(env, clock)


def test_sht31_crc_is_the_datasheet_s() -> None:
    assert crc8(b"\xbe\xef") == 0x92  # the datasheet's example


def test_sht31_absent_is_device_not_found(bus: SimI2CBus, clock: FakeClock) -> None:
    with pytest.raises(DeviceNotFoundError, match=r"^SHT31 @0x45 on i2c-1: no answer$"):
        SHT31Env(bus, address=0x45)


# --- MotorBank on three PCA9685 ----------------------------------------------------------------

CAP = 0.8
POLARITIES = (1, -1, 1, 1, 1, 1, 1, 1, 1, 1, 1, -1)


def _hats(bus: SimI2CBus, clock: FakeClock) -> dict[int, SimPCA9685]:
    hats = {address: SimPCA9685(now_s=clock.now, address=address) for address in (0x60, 0x61, 0x62)}
    for hat in hats.values():
        bus.attach(hat)
    return hats


def _chip_throttles(hats: dict[int, SimPCA9685]) -> list[float | None]:
    """Motor 1..12 as the chips decode them (default wiring: 4 per HAT, in address order)."""
    return [hats[a].motor_throttle(ch) for a in (0x60, 0x61, 0x62) for ch in (1, 2, 3, 4)]


def _assert_chip_throttles(hats: dict[int, SimPCA9685], want: list[float]) -> None:
    got = _chip_throttles(hats)
    bad = [
        (i + 1, w, g)
        for i, (w, g) in enumerate(zip(want, got, strict=True))
        if g is None or abs(g - w) > 2 * PWM_STEP
    ]
    assert bad == [], f"(motor, want, got) off the chips: {bad}"


@pytest.fixture(params=WRITERS)
def writer(request: pytest.FixtureRequest) -> str:
    """Every MotorBank test runs with both writers (motors.writer)."""
    return request.param


@pytest.fixture
def make_bank(writer: str) -> Callable[[SimI2CBus], MotorBank]:
    def make(bus: SimI2CBus) -> MotorBank:
        return MotorBank(bus, default_wiring(POLARITIES), cap=CAP, bus_name="i2c-1", writer=writer)

    return make


def test_motors_start_braked(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    _assert_chip_throttles(hats, [0.0] * 12)
    assert bank.last_throttles == (0.0,) * 12
    assert all(hat.pwm_frequency_hz == pytest.approx(1526, abs=1) for hat in hats.values())


def test_motors_throttles_polarity_and_cap_on_the_chips(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    asked = [0.5, 0.5, -0.3, 1.0, -1.0, 0.25, 0.0, 0.1, math.nan, math.inf, -0.79, 0.6]
    commanded = bank.set_throttles(asked)
    want_commanded = (0.5, 0.5, -0.3, CAP, -CAP, 0.25, 0.0, 0.1, 0.0, 0.0, -0.79, 0.6)
    assert commanded == pytest.approx(want_commanded)
    assert bank.last_throttles == pytest.approx(want_commanded)
    want_chip = [t * p for t, p in zip(want_commanded, POLARITIES, strict=True)]
    assert want_chip[1] == -0.5 and want_chip[11] == -0.6  # polarity -1 on motors 2 and 12
    _assert_chip_throttles(hats, want_chip)


def test_motors_unchanged_are_not_rewritten(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank], writer: str
) -> None:
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    throttles = [0.3] * 12
    bank.set_throttles(throttles)
    bus.reset_stats()
    bank.set_throttles(throttles)
    assert bus.total_bytes == 0, f"want no bus traffic for unchanged throttles, got {bus.stats}"
    bank.set_throttles([*throttles[:4], 0.5, *throttles[5:]])  # motor 5 only: HAT 0x61 channel 1
    # DCMotor writes IN+ and IN- as two 5-byte channel writes; the direct writer IN+'s OFF only.
    want = (2, 10) if writer == "motorkit" else (1, 3)
    assert (bus.stats[0x61].transactions, bus.stats[0x61].bytes_written) == want
    assert bus.stats[0x60].transactions == bus.stats[0x62].transactions == 0
    assert hats[0x61].motor_throttle(1) == pytest.approx(0.5, abs=2 * PWM_STEP)
    bus.reset_stats()
    bank.set_throttles([*throttles[:4], 0.5, *throttles[5:]])
    assert bus.total_bytes == 0
    bank.set_throttles([*throttles[:4], 1.0, *throttles[5:]])  # capped to 0.8: a change
    assert bus.stats[0x61].transactions == (2 if writer == "motorkit" else 1)
    bus.reset_stats()
    bank.set_throttles([*throttles[:4], 0.95, *throttles[5:]])  # capped to 0.8 again: no change
    assert bus.total_bytes == 0


def test_motors_stop_all_writes_every_motor_regardless_of_cache(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank], writer: str
) -> None:
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    bank.set_throttles([0.4, -0.4] * 6)
    bank.stop_all()
    _assert_chip_throttles(hats, [0.0] * 12)
    bus.reset_stats()
    bank.stop_all()  # already 0 in the cache: written anyway (direct: all 8 bytes in one go)
    per_hat = 8 if writer == "motorkit" else 4
    assert [bus.stats[a].transactions for a in (0x60, 0x61, 0x62)] == [per_hat] * 3
    assert bank.last_throttles == (0.0,) * 12


def test_motors_absent_hat_is_listed_and_the_others_are_stopped(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    hats = [SimPCA9685(now_s=clock.now, address=a) for a in (0x60, 0x61)]
    for hat in hats:
        bus.attach(hat)
    bank = make_bank(bus)
    assert list(bank.missing) == [0x62] and "@0x62 on i2c-1: no answer" in bank.missing[0x62]
    assert all(t == 0.0 for hat in hats for t in hat.throttles()), "want M1..M8 braked"
    assert bank.motors_on(0x62) == (9, 10, 11, 12)
    with pytest.raises(ActuatorWriteError, match="motor 9 "):
        bank.stop_all()
    bank.stop_all(only_present=True)


def test_motors_hat_brown_out_is_seen_and_set_up_again(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    bank.set_throttles([0.5] * 12)
    assert bank.hat_ok(0x61)
    hats[0x61].power_on()  # brown-out: asleep, every output off
    assert hats[0x61].throttles() == [None] * 4
    assert not bank.hat_ok(0x61)
    bank.setup_hat(0x61)
    bank.set_throttles([0.5] * 12)
    got = [abs(t) for t in hats[0x61].throttles() if t is not None]
    assert got == pytest.approx([0.5] * 4, abs=1e-3), hats[0x61].throttles()


def test_motors_quick_check_sees_a_hat_that_stopped_taking_writes(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    """The once-a-second check (full=False: MODE1 and the inputs of the motor told most since
    they were last read back) sees a stuck chip as soon as a motor on it was told something new,
    not only at the full read."""
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    bank.set_throttles([0.5] * 12)
    assert bank.hat_ok(0x61, full=False)
    hats[0x61].frozen = True  # ACKs every write, takes none; MODE1 still reads as set up
    bank.set_throttles([0.5] * 12)  # nothing new told: nothing to see yet
    assert bank.hat_ok(0x61, full=False)
    bank.set_throttles([0.5] * 5 + [0.3] + [0.5] * 6)  # M6 (on 0x61) told 0.3
    assert not bank.hat_ok(0x61, full=False)
    assert bank.hat_ok(0x60, full=False) and bank.hat_ok(0x62, full=False)
    hats[0x61].frozen = False
    bank.set_throttles([0.5] * 5 + [0.4] + [0.5] * 6)
    assert not bank.hat_ok(0x61, full=False), "want no trust from a read-back alone"
    assert bank.setup_hat(0x61, verify=True)
    assert bank.hat_ok(0x61, full=False)


def test_motors_a_stuck_hat_holding_what_it_is_told_passes_only_once_its_writes_take(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    """A chip frozen while driving what it is told (constant throttles) reads back right; once
    it failed a check, it passes again only after a set-up whose writes were seen to take, and
    its motors are reported undriven until then (whatever the writes' ACKs say)."""
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    told = [0.5] * 5 + [0.3] + [0.5] * 6
    bank.set_throttles([0.5] * 12)
    assert bank.hat_ok(0x61)  # every motor's inputs read back: M6 is the one told most next
    hats[0x61].frozen = True
    bank.set_throttles(told)
    assert not bank.hat_ok(0x61, full=False)  # M6 still drives 0.5
    on_61 = slice(4, 8)
    assert all(math.isnan(t) for t in bank.last_throttles[on_61]), bank.last_throttles
    assert not any(math.isnan(t) for t in bank.last_throttles[:4] + bank.last_throttles[8:])
    bank.set_throttles([0.5] * 12)  # told again what it froze with: its registers match
    assert not bank.hat_ok(0x61), "want a matching read-back of a failed HAT not to pass"
    assert not bank.setup_hat(0x61, verify=True), "want the stuck chip's set-up seen not to take"
    assert not bank.hat_ok(0x61)
    assert all(math.isnan(t) for t in bank.last_throttles[on_61]), bank.last_throttles
    hats[0x61].frozen = False
    assert not bank.hat_ok(0x61), "want no trust before a set-up"
    assert bank.setup_hat(0x61, verify=True)
    assert bank.hat_ok(0x61)
    assert bank.last_throttles == (0.5,) * 12
    read_by: dict[bool, int] = {}
    for verify in (False, True):  # False: the set-up at start-up, without the proof
        bus.reset_stats()
        bank.setup_hat(0x61, verify=verify)
        read_by[verify] = bus.stats[0x61].bytes_read
    assert read_by[True] == read_by[False] + 1, read_by  # MODE1 read back asleep


def test_motors_write_failure_names_motor_hat_and_bus_and_retries(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    bus.detach(0x62)
    with pytest.raises(ActuatorWriteError) as excinfo:
        bank.set_throttles([0.2] * 12)
    message = str(excinfo.value)
    for motor, channel in ((9, 1), (10, 2), (11, 3), (12, 4)):
        assert f"motor {motor} (HAT @0x62 channel {channel}) on i2c-1" in message, message
    assert "motor 8 " not in message
    # The motors on the answering HATs were still written.
    on_first_hat = [hats[0x60].motor_throttle(ch) for ch in (1, 3)]
    assert on_first_hat == pytest.approx([0.2, 0.2], abs=2 * PWM_STEP)
    assert all(math.isnan(t) for t in bank.last_throttles[8:])
    bus.attach(hats[0x62])
    bank.set_throttles([0.2] * 12)  # the failed motors are retried although the value is unchanged
    _assert_chip_throttles(hats, [0.2 * p for p in POLARITIES])


def test_a_failed_write_makes_every_motor_on_its_hat_unknown(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    """A HAT that failed a write may hold anything: a motor on it whose command did not change
    (so was not written) is no longer reported driven, and is written once the HAT answers."""
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    bank.set_throttles([0.3] * 12)
    bus.detach(0x61)
    changed_one = [0.3] * 12
    changed_one[5] = 0.4  # M6 changes, M5, M7, M8 (same HAT) do not
    with pytest.raises(ActuatorWriteError, match="motor 6 "):
        bank.set_throttles(changed_one)
    unknown = [m + 1 for m, t in enumerate(bank.last_throttles) if math.isnan(t)]
    assert unknown == [5, 6, 7, 8], f"want M5..M8 unknown, got {unknown}"
    bus.attach(hats[0x61])
    bank.set_throttles(changed_one)
    assert not any(math.isnan(t) for t in bank.last_throttles), bank.last_throttles
    _assert_chip_throttles(hats, [t * p for t, p in zip(changed_one, POLARITIES)])


def test_the_direct_writer_leaves_the_chips_as_motorkit_does_with_fewer_bytes(
    clock: FakeClock,
) -> None:
    buses = {w: SimI2CBus() for w in WRITERS}
    hats = {w: _hats(bus, clock) for w, bus in buses.items()}
    banks = {
        w: MotorBank(bus, default_wiring(POLARITIES), cap=CAP, writer=w) for w, bus in buses.items()
    }
    for bus in buses.values():
        bus.reset_stats()
    steps = [0.0, 0.3, 0.3004, 0.31, -0.31, 0.0, 0.8, 1.0, -0.8, 0.001, -0.0002, 0.5, 0.25]
    for k, t in enumerate(steps):
        throttles = [t * (1 if (m + k) % 3 else -0.5) for m in range(12)]
        for bank in banks.values():
            bank.set_throttles(throttles)
        for address in (0x60, 0x61, 0x62):
            registers = {
                w: bytes(hats[w][address].register(r) for r in range(256)) for w in WRITERS
            }
            assert registers["direct"] == registers["motorkit"], (k, t, hex(address))
    # One transaction per changed motor against MotorKit's two, and never more bytes.
    writes = {w: sum(st.transactions for st in bus.stats.values()) for w, bus in buses.items()}
    assert 2 * writes["direct"] == writes["motorkit"], writes
    sent = {w: bus.total_bytes for w, bus in buses.items()}
    assert sent["direct"] < sent["motorkit"], sent


def test_the_direct_writer_rewrites_all_of_a_motor_after_a_failed_write(clock: FakeClock) -> None:
    bus = SimI2CBus()
    hats = _hats(bus, clock)
    bank = MotorBank(bus, default_wiring(POLARITIES), cap=CAP, writer="direct")
    bank.set_throttles([0.4] * 12)
    bus.detach(0x60)
    with pytest.raises(ActuatorWriteError):
        bank.set_throttles([0.5] * 12)
    bus.attach(hats[0x60])
    bus.reset_stats()
    bank.set_throttles([0.5] * 12)  # the writes that failed are retried in full
    assert bus.stats[0x60].transactions == 4 and bus.stats[0x60].bytes_written == 4 * 9
    _assert_chip_throttles(hats, [0.5 * p for p in POLARITIES])


def test_motors_stop_all_tries_every_motor_then_raises(
    bus: SimI2CBus, clock: FakeClock, make_bank: Callable[[SimI2CBus], MotorBank]
) -> None:
    hats = _hats(bus, clock)
    bank = make_bank(bus)
    bank.set_throttles([0.5] * 12)
    bus.detach(0x60)
    with pytest.raises(ActuatorWriteError, match=r"stop_all: 4 motor\(s\) failed") as excinfo:
        bank.stop_all()
    assert "HAT @0x60" in str(excinfo.value) and "HAT @0x61" not in str(excinfo.value)
    assert _chip_throttles(hats)[4:] == [0.0] * 8
