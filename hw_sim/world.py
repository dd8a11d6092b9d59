"""The simulated robot: a plant, one I2C bus and the chips on it, and its acoustic modem.

The bus steps the physics to the event loop's time before every transaction, so each chip answers
with the truth of that instant; each SimPCA9685 reports decoded motor throttles back to the plant.
The wiring here (motor i on HAT 0x60 + (i-1)//4, channel (i-1)%4 + 1) is the hardware's, written
independently of the firmware's config: a wrong config shows up as a wrong robot, as it would.
Each chip sits on the bus behind a FaultyChip, so ``inject_fault`` can break it (hw_sim/faults.py);
the physics is stepped through every fault edge in time order, so a HAT that loses power stops its
motors at that instant, not at the next bus access.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
import numpy.typing as npt

from hw_sim.acoustic import AcousticChannel
from hw_sim.chips.bno055 import ImuTruth, SimBNO055
from hw_sim.chips.ms5837 import SimMS5837
from hw_sim.chips.pca9685 import SimPCA9685
from hw_sim.chips.sht31 import SimSHT31
from hw_sim.faults import FaultableChip, FaultyChip
from hw_sim.i2c_bus import DEFAULT_TIMING, BusTiming, DeviceStats, SimI2CBus
from hw_sim.modem import SimNanomodem
from hw_sim.plant import G_MPS2, MOTOR_COUNT, Plant, PlantParams

HAT_ADDRESSES = (0x60, 0x61, 0x62)
# A chip access sees the physics at most this old (s). The motors' burst of register writes (one
# transaction each, ~0.3 ms apart on the wire) then costs one integration step, not one each:
# 2.5 ms (half an integration step) of a throttle change is far inside the flagella's lag, of
# motion 0.1 mm.
STALE_MAX_S = 2.5e-3
FAULT_DEVICES = ("ms5837", "bno055", "sht31", "hat0", "hat1", "hat2", "modem")
"""Device names for ``SimWorld.inject_fault``; hat0..hat2 are the HATs at 0x60..0x62."""
TRUTH_COLUMNS = (
    "true_x_m",
    "true_y_m",
    "true_depth_m",
    "true_heading_deg",
    "true_roll_deg",
    "true_pitch_deg",
    "i2c_busy_ms",
)


class SimWorld:
    """Everything below the firmware's bus seam, on one clock (seconds, the event loop's time)."""

    def __init__(
        self,
        params: PlantParams,
        now_s: Callable[[], float],
        depth_m: float,
        heading_deg: float,
        seed: int,
        channel: AcousticChannel,
        modem_address: int,
        bus_timing: BusTiming = DEFAULT_TIMING,
        on_wire: Callable[[float], None] | None = None,
    ) -> None:
        """on_wire: told each bus transaction's wire time (s), for the bus worker's held clock."""
        self.now_s = now_s
        # Before launch the robot sits on deck: its depth sensor reads the air (the daemon
        # zeroes itself there); the plant already floats at the start depth, at rest.
        self.on_deck = False
        self.plant = Plant(params, depth_m=depth_m, heading_deg=heading_deg, t0_s=now_s())
        field = np.array(params.mag_motor_ut, dtype=float)  # 12 x 3
        self._motor_field = field if field.any() else None
        rng = np.random.default_rng(seed)
        # Faults draw from their own stream, so injecting one leaves the sensor noise unchanged.
        fault_rng = np.random.default_rng([seed, 0xFA])
        self.bus = SimI2CBus("sim-i2c", before_access=self.step, timing=bus_timing, on_wire=on_wire)
        self.depth_chip = SimMS5837(
            self._pressure_truth,
            now_s,
            rng=rng,
            pressure_noise_pa=params.depth_noise_m * params.water_density_kgm3 * G_MPS2,
        )
        horizontal_ut = math.hypot(*params.mag_field_world_ut[:2])
        self.imu_chip = SimBNO055(
            self._imu_truth,
            now_s,
            rng=rng,
            mag_noise_ut=horizontal_ut * math.radians(params.heading_noise_deg),
            mag_hard_iron_ut=params.mag_hard_iron_ut,
            mag_soft_iron=params.mag_soft_iron,
        )
        self.env_chip = SimSHT31(
            lambda: (self.plant.hull_temp_c, self.plant.hull_rh_pct), now_s, rng=rng
        )
        self.hats = [SimPCA9685(now_s, address=a) for a in HAT_ADDRESSES]
        chips: dict[str, FaultableChip] = {
            "ms5837": self.depth_chip,
            "bno055": self.imu_chip,
            "sht31": self.env_chip,
            **{f"hat{i}": hat for i, hat in enumerate(self.hats)},
        }
        self._faulty = {name: FaultyChip(chip, now_s, fault_rng) for name, chip in chips.items()}
        self._next_edge_s = math.inf  # the earliest fault edge not yet taken (s)
        for faulty in self._faulty.values():
            self.bus.attach(faulty)
        for hat_index, hat in enumerate(self.hats):
            hat.add_listener(self._motor_listener(hat_index))
        # The acoustic modem rides on the robot: ranges and propagation follow the plant.
        self.channel = channel
        self.modem = SimNanomodem(
            modem_address, channel, self._modem_position, now_s, rng=fault_rng
        )
        self._truth_busy_s = 0.0  # bus.busy_s at the last truth() row
        # What the firmware is told to open; a test may point it at a device path instead.
        self.modem_port_override: str | None = None

    def _modem_position(self) -> np.ndarray:
        self.step()
        return self.plant.position_m

    def inject_fault(self, device: str, kind: str, start_s: float, duration_s: float) -> None:
        """Break ``device`` (FAULT_DEVICES) with ``kind`` (hw_sim.faults.FAULT_KINDS).

        The fault acts on [start_s, start_s + duration_s), event loop seconds (hw_sim/faults.py
        and hw_sim/modem.py give the semantics). ValueError for an unknown device or kind.
        """
        if device == "modem":
            self.modem.inject_fault(kind, start_s, duration_s)
        elif device in self._faulty:
            self._faulty[device].inject(kind, start_s, duration_s)
            self._next_edge_s = self._earliest_edge()
        else:
            raise ValueError(f"fault device {device!r} is not one of {', '.join(FAULT_DEVICES)}")

    def step(self) -> None:
        """Bring the physics to the current time, within STALE_MAX_S (called before every bus
        transaction).

        Chip fault edges on the way (power lost, data frozen) take effect at their own times.
        """
        now_s = self.now_s()
        while self._next_edge_s <= now_s:
            edge_s = self._next_edge_s
            self.plant.advance_to(edge_s)
            for f in self._faulty.values():
                f.catch_up(edge_s)
            self._next_edge_s = self._earliest_edge()
        if now_s - self.plant.t_s >= STALE_MAX_S:
            self.plant.advance_to(now_s)

    def _earliest_edge(self) -> float:
        # Cached by step(): every bus transaction steps the world, and faults are rare.
        return min(f.timeline.next_edge_s for f in self._faulty.values())

    def _motor_listener(self, hat_index: int) -> Callable[[int, float | None], None]:
        def on_change(channel: int, throttle: float | None) -> None:
            self.plant.set_throttle(4 * hat_index + channel, throttle)

        return on_change

    def _pressure_truth(self) -> tuple[float, float]:
        if self.on_deck:
            return self.plant.air_pressure_pa, self.plant.water_temp_c
        return self.plant.pressure_pa, self.plant.water_temp_c

    def _imu_truth(self) -> ImuTruth:
        p = self.plant
        return ImuTruth(
            accel_body_mps2=p.accel_body_mps2,
            gyro_body_radps=p.omega_body_radps,
            mag_body_ut=p.mag_body_ut + self._motor_field_ut(),
            quat_wxyz=p.quat_wxyz,
            temperature_c=p.hull_temp_c,
        )

    def _motor_field_ut(self) -> npt.NDArray[np.float64]:
        """The motors' stray field at the magnetometer (uT, body): each motor's
        plant.mag_motor_ut times the throttle its chip outputs (none: coasting)."""
        field = self._motor_field
        if field is None:
            return np.zeros(3)
        throttles = [0.0 if t is None else t for t in self.decoded_throttles()]
        return np.asarray(throttles) @ field

    def bus_stats(self) -> dict[str, DeviceStats]:
        """The bus's counters per chip, by the names of FAULT_DEVICES."""
        return {name: self.bus.stats[chip.address] for name, chip in self._faulty.items()}

    def reset_bus_stats(self) -> None:
        """Zero the bus's counters (the truth column's wire time starts again too)."""
        self.bus.reset_stats()
        self._truth_busy_s = 0.0

    def decoded_throttles(self) -> list[float | None]:
        """Motor 1..12 throttles as the PCA9685 registers hold them now."""
        out: list[float | None] = []
        for hat in self.hats:
            out.extend(hat.throttles())
        assert len(out) == MOTOR_COUNT
        return out

    def truth(self) -> Mapping[str, float]:
        """True state for the telemetry log (world ENU, GC)."""
        self.step()
        p = self.plant
        x_m, y_m, _ = p.position_m
        busy_s, self._truth_busy_s = self.bus.busy_s - self._truth_busy_s, self.bus.busy_s
        return {
            "true_x_m": float(x_m),
            "true_y_m": float(y_m),
            "true_depth_m": p.depth_m,
            "true_heading_deg": p.heading_deg,
            "true_roll_deg": p.roll_deg,
            "true_pitch_deg": p.pitch_deg,
            "i2c_busy_ms": 1000.0 * max(busy_s, 0.0),
        }
