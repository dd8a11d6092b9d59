"""SimPCA9685: the NXP PCA9685 16-channel 12-bit PWM controller of an Adafruit DC Motor HAT.

Datasheet parts modelled (summarised in docs/hardware.md section 5): the 256-byte register file
(MODE1 0x00, MODE2 0x01, LEDn_ON_L..LEDn_OFF_H at 0x06 + 4n, ALL_LED_ON_L..ALL_LED_OFF_H 0xFA..0xFD,
PRE_SCALE 0xFE) with power-on defaults; MODE1 auto-increment (AI, bit 5), SLEEP (bit 4: oscillator
off, outputs off, the only state in which PRE_SCALE can be written) and RESTART (bit 7: set when
SLEEP is entered with PWM running; outputs stay off after waking until 1 is written to it, no
sooner than 500 us after SLEEP was cleared, or until a LED register is written); the full-on /
full-off bits (bit 4 of LEDn_ON_H / LEDn_OFF_H, full-off wins); ALL_LED writes go to every channel
and read 0. Not modelled: MODE2 output options, sub-addresses, all-call, the software-reset general
call, EXTCLK.

Fault injection (hw_sim/faults.py): ``power_on()`` (outputs off: the listeners hear every motor
coast), and ``frozen``, under which writes are ACKed and move the register pointer but change no
register and no output.

Decoding for the physics: ``channel_duty`` is the fraction of each PWM period a channel is high, and
``motor_throttle`` turns the Adafruit MotorKit channel triplets (PWM, IN+, IN-) of the TB6612
drivers into a signed throttle, as MotorKit's DCMotor writes it.
"""

from collections.abc import Callable, Iterable

MotorListener = Callable[[int, float | None], None]

_MODE1 = 0x00
_MODE2 = 0x01
_LED0 = 0x06
_LED_END = _LED0 + 4 * 16  # 0x46: first reserved register
_ALL_LED = 0xFA
_PRESCALE = 0xFE
_MODE1_RESTART = 0x80
_MODE1_AI = 0x20
_MODE1_SLEEP = 0x10
_FULL_BIT = 0x10  # bit 4 of LEDn_ON_H / LEDn_OFF_H
_OSCILLATOR_STARTUP_S = 500e-6
_REFERENCE_CLOCK_HZ = 25e6

# MotorKit DC motor n -> (PWM, IN+, IN-) channels (adafruit_motorkit.MotorKit.motor1..4)
MOTOR_CHANNELS: dict[int, tuple[int, int, int]] = {
    1: (8, 9, 10),
    2: (13, 11, 12),
    3: (2, 3, 4),
    4: (7, 5, 6),
}
_CHANNEL_MOTOR = {ch: motor for motor, chans in MOTOR_CHANNELS.items() for ch in chans}


def _power_on_registers() -> bytearray:
    regs = bytearray(256)
    regs[_MODE1] = 0x11  # SLEEP, ALLCALL
    regs[_MODE2] = 0x04  # OUTDRV totem pole
    regs[0x02], regs[0x03], regs[0x04], regs[0x05] = 0xE2, 0xE4, 0xE8, 0xE0  # SUBADR1..3, ALLCALL
    for n in range(16):
        regs[_LED0 + 4 * n + 3] = _FULL_BIT  # LEDn full off
    regs[_PRESCALE] = 0x1E  # 200 Hz
    return regs


class SimPCA9685:
    """A simulated PCA9685 at ``address`` with MotorKit motor decoding and change listeners."""

    BOOT_TIME_S = 0.0
    """Power-up to first ACK, s (the oscillator's 500 us only delays the outputs)."""

    def __init__(self, now_s: Callable[[], float], address: int = 0x60) -> None:
        self.address = address
        self._now_s = now_s
        self._listeners: list[MotorListener] = []
        self._throttles: list[float | None] = [None] * 4
        self.frozen = False
        """Fault injection (``stuck``): writes change no register."""
        self.power_on()

    def power_on(self) -> None:
        """Power-on registers (MODE1 0x11 sleeping, all channels full off, PRE_SCALE 0x1E)."""
        self._regs = _power_on_registers()
        self._pointer = 0
        self._restart_pending = False
        self._awake_since_s: float | None = None  # None while sleeping
        self._notify((1, 2, 3, 4))

    # --- SimI2CDevice ---------------------------------------------------------------------------

    def i2c_write(self, data: bytes) -> None:
        """[register, byte, byte, ...]; with AI set the register pointer advances per byte."""
        if not data:
            return
        reg = data[0]
        auto_increment = self._regs[_MODE1] & _MODE1_AI
        if self.frozen:
            self._pointer = (reg + len(data) - 1) & 0xFF if auto_increment else reg
            return
        first_led = last_led = -1
        all_motors = all_led = False
        for value in data[1:]:
            if _LED0 <= reg < _LED_END:
                self._regs[reg] = value
                if first_led < 0:
                    first_led = reg
                last_led = reg
            elif reg == _MODE1:
                self._write_mode1(value)
                all_motors = True
            elif reg == _PRESCALE:
                if self._regs[_MODE1] & _MODE1_SLEEP:
                    self._regs[_PRESCALE] = value
            elif _ALL_LED <= reg < _PRESCALE:
                self._regs[_LED0 + (reg - _ALL_LED) : _LED_END : 4] = bytes((value,)) * 16
                all_motors = all_led = True
            elif reg < _LED0:
                self._regs[reg] = value
            # else: reserved registers and TestMode ignore writes
            if auto_increment:
                reg = (reg + 1) & 0xFF
        self._pointer = reg
        if (first_led >= 0 or all_led) and self._restart_pending and not self.sleeping:
            # Writing a PWM register ends the restart wait (datasheet: RESTART cleared).
            self._restart_pending = False
            all_motors = True
        if all_motors:
            self._notify((1, 2, 3, 4))
        elif first_led >= 0:
            first_ch = (first_led - _LED0) >> 2
            last_ch = (last_led - _LED0) >> 2
            if first_ch == last_ch:  # the usual 5-byte channel write
                motor = _CHANNEL_MOTOR.get(first_ch)
                if motor is not None:
                    self._notify((motor,))
            else:
                channels = range(first_ch, last_ch + 1)
                self._notify(sorted({_CHANNEL_MOTOR[c] for c in channels if c in _CHANNEL_MOTOR}))

    def i2c_read(self, n: int) -> bytes:
        """Registers from the pointer; ALL_LED and reserved registers read 0."""
        reg = self._pointer
        if self._regs[_MODE1] & _MODE1_AI:
            out = bytearray(n)
            for i in range(n):
                out[i] = self._read_register(reg)
                reg = (reg + 1) & 0xFF
            self._pointer = reg
            return bytes(out)
        return bytes((self._read_register(reg),)) * n

    # --- decoding -------------------------------------------------------------------------------

    def channel_duty(self, channel: int) -> float:
        """Fraction of the PWM period channel 0..15 drives high, in [0, 1] (0 while outputs off)."""
        if self._awake_since_s is None or self._restart_pending:
            return 0.0
        return self._register_duty(channel)

    def motor_throttle(self, motor: int) -> float | None:
        """MotorKit motor 1..4 as a throttle in [-1, 1]; 0.0 = brake, None = coast (both inputs
        off, or the PWM pin off).

        IN+ high drives forward, IN- high backward, both high brake. With both inputs switching
        (DCMotor's slow-decay mode) and equal ON phases, the time-average drive is d(IN+) - d(IN-);
        that formula also covers the one-sided cases. A partial PWM pin scales the result.
        """
        pwm, in_pos, in_neg = MOTOR_CHANNELS[motor]
        d_pwm = self.channel_duty(pwm)
        d_pos = self.channel_duty(in_pos)
        d_neg = self.channel_duty(in_neg)
        if d_pwm == 0.0 or (d_pos == 0.0 and d_neg == 0.0):
            return None
        return (d_pos - d_neg) * d_pwm

    def throttles(self) -> list[float | None]:
        """motor_throttle of motors 1..4."""
        return list(self._throttles)

    def add_listener(self, callback: MotorListener) -> None:
        """Call ``callback(motor, throttle)`` when a write changes a motor's decoded throttle."""
        self._listeners.append(callback)

    @property
    def sleeping(self) -> bool:
        """MODE1 SLEEP: oscillator off, all outputs off."""
        return self._awake_since_s is None

    @property
    def pwm_frequency_hz(self) -> float:
        """Output frequency from PRE_SCALE with the internal 25 MHz oscillator."""
        return _REFERENCE_CLOCK_HZ / 4096 / (self._regs[_PRESCALE] + 1)

    def register(self, reg: int) -> int:
        """Register ``reg`` as the chip would read it (for tests)."""
        return self._read_register(reg)

    # --- internals ------------------------------------------------------------------------------

    def _read_register(self, reg: int) -> int:
        if reg == _MODE1:
            return (self._regs[_MODE1] & ~_MODE1_RESTART) | (
                _MODE1_RESTART if self._restart_pending else 0
            )
        if _LED_END <= reg < _PRESCALE:
            return 0  # reserved registers and ALL_LED (write-only) read 0
        return self._regs[reg]

    def _register_duty(self, channel: int) -> float:
        base = _LED0 + 4 * channel
        regs = self._regs
        if regs[base + 3] & _FULL_BIT:
            return 0.0
        if regs[base + 1] & _FULL_BIT:
            return 1.0
        on = ((regs[base + 1] & 0x0F) << 8) | regs[base]
        off = ((regs[base + 3] & 0x0F) << 8) | regs[base + 2]
        return ((off - on) & 0x0FFF) / 4096.0

    def _write_mode1(self, value: int) -> None:
        was_sleeping = self._awake_since_s is None
        now_sleeping = bool(value & _MODE1_SLEEP)
        if now_sleeping and not was_sleeping:
            self._awake_since_s = None
            if not self._restart_pending and any(self._register_duty(ch) for ch in range(16)):
                self._restart_pending = True
        elif was_sleeping and not now_sleeping:
            self._awake_since_s = self._now_s()
        elif (
            value & _MODE1_RESTART
            and self._restart_pending
            and self._awake_since_s is not None
            and self._now_s() - self._awake_since_s >= _OSCILLATOR_STARTUP_S
        ):
            self._restart_pending = False
        # RESTART is a status bit kept apart; writing 0 to it has no effect.
        self._regs[_MODE1] = value & ~_MODE1_RESTART

    def _notify(self, motors: Iterable[int]) -> None:
        for motor in motors:
            throttle = self.motor_throttle(motor)
            if throttle != self._throttles[motor - 1]:
                self._throttles[motor - 1] = throttle
                for callback in self._listeners:
                    callback(motor, throttle)
