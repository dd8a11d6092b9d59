"""SimI2CBus against smbus2.SMBus and Blinka's busio.I2C: every public method, the wire, the errors.

Each method has a test of its own, named test_smbus_<method> or test_busio_<method>;
test_every_public_method_is_simulated_and_tested enforces that against the installed smbus2 and
busio. The SMBus calls are made through ``FakeChipDriver``, a small driver of the tests' own that
uses only smbus2's documented API. The expected bytes on the wire are the SMBus protocol as Linux
emulates it over I2C (drivers/i2c/i2c-core-smbus.c, i2c_smbus_xfer_emulated); the PEC is computed
here again (CRC-8, polynomial 0x07), independently of hw_sim.
"""

import errno
import inspect
from collections.abc import Callable

import busio
import pytest
import smbus2
from adafruit_bus_device.i2c_device import I2CDevice
from smbus2 import I2cFunc, i2c_msg

from hw_sim.i2c_bus import BCM2835, I2C_GPIO, I2CAdapter, SimI2CBus

ADDR = 0x40
ABSENT = 0x50
ADAPTERS = pytest.mark.parametrize("adapter", [BCM2835, I2C_GPIO], ids=lambda a: a.name)

Wire = list[tuple[str, bytes]]


def W(*data: int) -> tuple[str, bytes]:
    """A write message as the chip saw it."""
    return ("W", bytes(data))


def R(*data: int) -> tuple[str, bytes]:
    """The bytes the chip sent in one i2c_read call."""
    return ("R", bytes(data))


def crc8_smbus(data: bytes) -> int:
    """SMBus PEC (CRC-8/SMBUS: poly 0x07, init 0, no reflection, no final XOR)."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def test_pec_reference_matches_the_crc8_smbus_check_value() -> None:
    got = crc8_smbus(b"123456789")
    assert got == 0xF4, f"want CRC-8/SMBUS check value 0xf4, got {got:#04x}"


class FakeSMBusChip:
    """An SMBus chip for these tests: 256 byte registers with auto-increment, plus two commands.

    A write sets the register pointer and stores the bytes after it; a read sends registers
    from the pointer on. PROC_NEGATE [lo, hi] answers the word's bitwise NOT (a process call);
    BLOCK_PROC_REVERSE [count, data...] answers the block reversed (a block process call). Past
    the end of an answer the chip sends 0xFF, as an undriven bus reads. Every message is logged.
    """

    PROC_NEGATE = 0xF0
    BLOCK_PROC_REVERSE = 0xF1

    def __init__(self, address: int = ADDR) -> None:
        self.address = address
        self.regs = bytearray(range(256))
        self.pointer = 0
        self.wire: Wire = []
        self._answer: bytes | None = None

    def i2c_write(self, data: bytes) -> None:
        self.wire.append(("W", data))
        self._answer = None
        if not data:
            return
        if data[0] == self.PROC_NEGATE and len(data) == 3:
            word = data[1] | data[2] << 8
            self._answer = (~word & 0xFFFF).to_bytes(2, "little")
        elif data[0] == self.BLOCK_PROC_REVERSE and len(data) >= 2:
            block = data[2 : 2 + data[1]]
            self._answer = bytes((len(block),)) + block[::-1]
        else:
            self.pointer = data[0]
            for i, value in enumerate(data[1:]):
                self.regs[(self.pointer + i) & 0xFF] = value

    def i2c_read(self, n: int) -> bytes:
        if self._answer is not None:
            out = self._answer[:n].ljust(n, b"\xff")
            self._answer = self._answer[n:]
        else:
            out = bytes(self.regs[(self.pointer + i) & 0xFF] for i in range(n))
            self.pointer = (self.pointer + n) & 0xFF
        self.wire.append(("R", out))
        return out


class FakeChipDriver:
    """A small driver for FakeSMBusChip written only against smbus2's documented API.

    ``bus`` is anything with smbus2.SMBus's methods: the real SMBus on a Pi, SimI2CBus here.
    """

    STATUS = 0x00
    CONFIG = 0x01
    THRESHOLD = 0x10  # a 16-bit register, low byte first
    NAME = 0x20  # an SMBus block: count byte, then the bytes
    TABLE = 0x40  # plain registers read and written in bursts

    def __init__(self, bus: smbus2.SMBus, address: int = ADDR) -> None:
        self.bus = bus
        self.address = address

    def present(self) -> bool:
        try:
            self.bus.write_quick(self.address)
        except OSError:
            return False
        return True

    def command(self, value: int) -> None:
        self.bus.write_byte(self.address, value)

    def next_byte(self) -> int:
        return self.bus.read_byte(self.address)

    def set_config(self, value: int) -> None:
        self.bus.write_byte_data(self.address, self.CONFIG, value)

    def config(self) -> int:
        return self.bus.read_byte_data(self.address, self.CONFIG)

    def set_threshold(self, value: int) -> None:
        self.bus.write_word_data(self.address, self.THRESHOLD, value)

    def threshold(self) -> int:
        return self.bus.read_word_data(self.address, self.THRESHOLD)

    def negate(self, value: int) -> int:
        return self.bus.process_call(self.address, FakeSMBusChip.PROC_NEGATE, value)

    def set_name(self, name: bytes) -> None:
        self.bus.write_block_data(self.address, self.NAME, list(name))

    def name(self) -> bytes:
        return bytes(self.bus.read_block_data(self.address, self.NAME))

    def reverse(self, data: list[int]) -> list[int]:
        return self.bus.block_process_call(self.address, FakeSMBusChip.BLOCK_PROC_REVERSE, data)

    def write_table(self, values: list[int]) -> None:
        self.bus.write_i2c_block_data(self.address, self.TABLE, values)

    def table(self, n: int) -> list[int]:
        return self.bus.read_i2c_block_data(self.address, self.TABLE, n)

    def raw_read(self, register: int, n: int) -> bytes:
        write, read = i2c_msg.write(self.address, [register]), i2c_msg.read(self.address, n)
        self.bus.i2c_rdwr(write, read)
        return bytes(read)


def make_bus(adapter: I2CAdapter = BCM2835) -> tuple[SimI2CBus, FakeSMBusChip, list[int]]:
    """A bus with one FakeSMBusChip at ADDR; the list counts before_access calls."""
    calls: list[int] = []
    bus = SimI2CBus("test-bus", before_access=lambda: calls.append(1), adapter=adapter)
    chip = FakeSMBusChip()
    bus.attach(chip)
    return bus, chip, calls


def driver_on(bus: SimI2CBus) -> FakeChipDriver:
    return FakeChipDriver(bus)  # type: ignore[arg-type]  # SimI2CBus stands in for SMBus


def assert_wire(chip: FakeSMBusChip, want: Wire) -> None:
    assert chip.wire == want, f"want wire {want}, got {chip.wire}"


def assert_one_transaction(bus: SimI2CBus, calls: list[int]) -> None:
    got = (bus.stats[ADDR].transactions, len(calls))
    assert got == (1, 1), f"want 1 transaction and 1 before_access, got {got}"


def assert_errno(info: pytest.ExceptionInfo[OSError], want: int) -> None:
    got = info.value.errno
    assert got == want, f"want errno {want} ({errno.errorcode[want]}), got {got}: {info.value}"


# --- the surfaces are complete --------------------------------------------------------------


def _public(cls: type) -> list[str]:
    return sorted(n for n in dir(cls) if not n.startswith("_"))


@pytest.mark.parametrize(
    ("prefix", "real"), [("smbus", smbus2.SMBus), ("busio", busio.I2C)], ids=["smbus2", "busio"]
)
def test_every_public_method_is_simulated_and_tested(prefix: str, real: type) -> None:
    for name in _public(real):
        assert hasattr(SimI2CBus, name), f"SimI2CBus lacks {real.__name__}.{name}"
        assert f"test_{prefix}_{name}" in globals(), f"no test_{prefix}_{name} for {name}"
        real_attr, sim_attr = getattr(real, name), getattr(SimI2CBus, name)
        if isinstance(real_attr, property):
            assert isinstance(sim_attr, property) and sim_attr.fset, f"{name}: want a property"
            continue
        want = list(inspect.signature(real_attr).parameters.values())
        got = list(inspect.signature(sim_attr).parameters.values())
        assert [(p.name, p.kind) for p in got] == [(p.name, p.kind) for p in want], (
            f"{name}: want parameters {want}, got {got}"
        )
        for w, g in zip(want, got):
            if w.default is not inspect.Parameter.empty:
                assert g.default == w.default, f"{name}({w.name}): want default {w.default!r}"


def test_smbus_funcs_reports_the_adapters_functionality() -> None:
    pi, gpio = SimI2CBus(adapter=BCM2835).funcs, SimI2CBus(adapter=I2C_GPIO).funcs
    assert pi == I2cFunc.I2C | I2cFunc.SMBUS_EMUL, f"i2c-bcm2835 reports I2C|SMBUS_EMUL, got {pi!r}"
    assert not pi & I2cFunc.SMBUS_READ_BLOCK_DATA, "the Pi's controller has no block read"
    assert gpio & I2cFunc.SMBUS_READ_BLOCK_DATA and gpio & I2cFunc.SMBUS_BLOCK_PROC_CALL
    assert pi & I2cFunc.SMBUS_PEC and gpio & I2cFunc.SMBUS_PEC, "PEC is part of SMBUS_EMUL"


# --- smbus2.SMBus: one test per method --------------------------------------------------------


@ADAPTERS
def test_smbus_write_quick(adapter: I2CAdapter) -> None:
    bus, chip, calls = make_bus(adapter)
    assert driver_on(bus).present() is True
    assert_wire(chip, [W()])
    assert_one_transaction(bus, calls)
    assert FakeChipDriver(bus, ABSENT).present() is False  # type: ignore[arg-type]
    with pytest.raises(OSError) as info:
        bus.write_quick(ABSENT)
    assert_errno(info, adapter.no_ack_errno)
    bus.enable_pec()
    chip.wire.clear()
    bus.write_quick(ADDR)
    assert_wire(chip, [W()])  # the kernel never adds PEC to a quick command


def test_smbus_read_byte() -> None:
    bus, chip, calls = make_bus()
    chip.pointer = 0x33
    assert driver_on(bus).next_byte() == 0x33
    assert_wire(chip, [R(0x33)])  # receive byte: a lone read, no register byte
    assert_one_transaction(bus, calls)


def test_smbus_write_byte() -> None:
    bus, chip, calls = make_bus()
    driver = driver_on(bus)
    driver.command(0x42)
    assert_wire(chip, [W(0x42)])
    assert_one_transaction(bus, calls)
    driver.command(0x142)  # smbus2's c_uint8 keeps the low byte, so the Pi sends 0x42 too
    assert chip.wire[-1] == W(0x42), f"got {chip.wire[-1]}"


def test_smbus_read_byte_data() -> None:
    bus, chip, calls = make_bus()
    chip.regs[FakeChipDriver.CONFIG] = 0xA5
    assert driver_on(bus).config() == 0xA5
    assert_wire(chip, [W(FakeChipDriver.CONFIG), R(0xA5)])
    assert_one_transaction(bus, calls)  # write, repeated start, read


def test_smbus_write_byte_data() -> None:
    bus, chip, calls = make_bus()
    driver_on(bus).set_config(0x5A)
    assert_wire(chip, [W(FakeChipDriver.CONFIG, 0x5A)])
    assert chip.regs[FakeChipDriver.CONFIG] == 0x5A
    assert_one_transaction(bus, calls)


def test_smbus_read_word_data() -> None:
    bus, chip, calls = make_bus()
    chip.regs[0x10:0x12] = b"\x34\x12"
    got = driver_on(bus).threshold()
    assert got == 0x1234, f"want 0x1234 (low byte first), got {got:#06x}"
    assert_wire(chip, [W(0x10), R(0x34, 0x12)])
    assert_one_transaction(bus, calls)


def test_smbus_write_word_data() -> None:
    bus, chip, calls = make_bus()
    driver = driver_on(bus)
    driver.set_threshold(0xBEEF)
    assert_wire(chip, [W(0x10, 0xEF, 0xBE)])  # low byte first
    assert_one_transaction(bus, calls)
    driver.set_threshold(0x1BEEF)  # smbus2's c_uint16 keeps the low 16 bits
    assert chip.wire[-1] == W(0x10, 0xEF, 0xBE), f"got {chip.wire[-1]}"


def test_smbus_process_call() -> None:
    bus, chip, calls = make_bus()
    got = driver_on(bus).negate(0x1234)
    assert got == 0xEDCB, f"want ~0x1234 = 0xedcb, got {got:#06x}"
    assert_wire(chip, [W(0xF0, 0x34, 0x12), R(0xCB, 0xED)])
    assert_one_transaction(bus, calls)


def test_smbus_read_block_data_takes_the_count_byte_where_the_adapter_can() -> None:
    bus, chip, calls = make_bus(I2C_GPIO)
    chip.regs[0x20:0x24] = b"\x03abc"
    assert driver_on(bus).name() == b"abc"
    # One read message: the count byte, then as many bytes as it says.
    assert_wire(chip, [W(0x20), R(3), R(*b"abc")])
    assert_one_transaction(bus, calls)
    assert bus.stats[ADDR].bytes_read == 4


@pytest.mark.parametrize("count", [0, 33])
def test_smbus_read_block_data_refuses_a_count_outside_1_to_32(count: int) -> None:
    bus, chip, _ = make_bus(I2C_GPIO)
    chip.regs[0x20] = count
    with pytest.raises(OSError) as info:
        bus.read_block_data(ADDR, 0x20)
    assert_errno(info, errno.EPROTO)
    assert_wire(chip, [W(0x20), R(count)])  # the master stops after the bad count


def test_smbus_read_block_data() -> None:
    # On the Pi (i2c-bcm2835, no I2C_M_RECV_LEN) only the count byte is read; the kernel then
    # hands back that many bytes of its zeroed buffer. Code for the robot must not use it.
    bus, chip, calls = make_bus(BCM2835)
    chip.regs[0x20:0x24] = b"\x03abc"
    assert driver_on(bus).name() == b"\x00\x00\x00"
    assert_wire(chip, [W(0x20), R(3)])
    assert_one_transaction(bus, calls)
    chip.regs[0x20] = 33
    with pytest.raises(OSError) as info:
        bus.read_block_data(ADDR, 0x20)
    assert_errno(info, errno.EPROTO)  # i2c_smbus_xfer_emulated: "Invalid block size returned"


def test_smbus_write_block_data() -> None:
    bus, chip, calls = make_bus()
    driver_on(bus).set_name(b"abc")
    assert_wire(chip, [W(0x20, 3, *b"abc")])  # the count byte goes first
    assert_one_transaction(bus, calls)
    with pytest.raises(ValueError):
        bus.write_block_data(ADDR, 0x20, [0] * 33)
    assert len(chip.wire) == 1, "an over-long block must not reach the bus"


@ADAPTERS
def test_smbus_block_process_call(adapter: I2CAdapter) -> None:
    bus, chip, calls = make_bus(adapter)
    got = driver_on(bus).reverse([1, 2, 3])
    if adapter.recv_len:
        assert got == [3, 2, 1], f"want the block reversed, got {got}"
        assert_wire(chip, [W(0xF1, 3, 1, 2, 3), R(3), R(3, 2, 1)])
    else:
        assert got == [0, 0, 0], f"want the Pi's zeroed buffer, got {got}"
        assert_wire(chip, [W(0xF1, 3, 1, 2, 3), R(3)])
    assert_one_transaction(bus, calls)
    with pytest.raises(ValueError):
        bus.block_process_call(ADDR, 0xF1, [0] * 33)


def test_smbus_read_i2c_block_data() -> None:
    bus, chip, calls = make_bus()
    chip.regs[0x40:0x44] = b"\x0a\x0b\x0c\x0d"
    assert driver_on(bus).table(4) == [0x0A, 0x0B, 0x0C, 0x0D]
    assert_wire(chip, [W(0x40), R(0x0A, 0x0B, 0x0C, 0x0D)])  # no count byte
    assert_one_transaction(bus, calls)
    assert driver_on(bus).table(0) == [], "a zero-length block read is legal"
    with pytest.raises(ValueError):
        bus.read_i2c_block_data(ADDR, 0x40, 33)  # smbus2's own check
    with pytest.raises(OSError) as info:
        bus.read_i2c_block_data(ADDR, 0x40, -1)  # 255 in smbus2's c_uint8: the kernel says no
    assert_errno(info, errno.EINVAL)


def test_smbus_write_i2c_block_data() -> None:
    bus, chip, calls = make_bus()
    driver_on(bus).write_table([7, 8, 9])
    assert_wire(chip, [W(0x40, 7, 8, 9)])  # no count byte
    assert chip.regs[0x40:0x43] == b"\x07\x08\x09"
    assert_one_transaction(bus, calls)
    with pytest.raises(ValueError):
        bus.write_i2c_block_data(ADDR, 0x40, [0] * 33)


def test_smbus_i2c_rdwr() -> None:
    bus, chip, calls = make_bus()
    chip.regs[0x80:0x83] = b"xyz"
    assert driver_on(bus).raw_read(0x80, 3) == b"xyz"
    assert_wire(chip, [W(0x80), R(*b"xyz")])
    assert_one_transaction(bus, calls)
    # The Pi's controller takes one read message, the last (bcm2835_i2c_xfer: EOPNOTSUPP).
    chip.wire.clear()
    with pytest.raises(OSError) as info:
        bus.i2c_rdwr(i2c_msg.read(ADDR, 1), i2c_msg.write(ADDR, [0]))
    assert_errno(info, errno.EOPNOTSUPP)
    assert_wire(chip, [])
    with pytest.raises(OSError) as info:
        bus.i2c_rdwr()
    assert_errno(info, errno.EINVAL)  # __i2c_transfer refuses zero messages
    with pytest.raises(OSError) as info:
        bus.i2c_rdwr(*[i2c_msg.write(ADDR, [0])] * 43)
    assert_errno(info, errno.EINVAL)  # I2C_RDWR_IOCTL_MAX_MSGS is 42


def test_smbus_i2c_rdwr_on_a_bit_banged_bus_takes_reads_in_any_order() -> None:
    bus, chip, calls = make_bus(I2C_GPIO)
    chip.pointer = 0x61
    first, second = i2c_msg.read(ADDR, 1), i2c_msg.read(ADDR, 2)
    bus.i2c_rdwr(first, i2c_msg.write(ADDR, [0x30]), second)
    assert (bytes(first), bytes(second)) == (b"\x61", b"\x30\x31")
    assert_one_transaction(bus, calls)


def test_smbus_i2c_rdwr_fills_no_buffer_when_the_transaction_fails() -> None:
    # i2cdev_ioctl_rdwr copies read data back only when i2c_transfer succeeded.
    bus, chip, _ = make_bus(I2C_GPIO)
    read = i2c_msg.read(ADDR, 2)
    with pytest.raises(OSError) as info:
        bus.i2c_rdwr(i2c_msg.write(ADDR, [0x10]), read, i2c_msg.write(ABSENT, [1]))
    assert_errno(info, errno.ENXIO)
    assert bytes(read) == b"\x00\x00", f"want the buffer untouched, got {bytes(read)!r}"
    assert_wire(chip, [W(0x10), R(0x10, 0x11)])  # the chip saw its part before the NACK


def test_smbus_enable_pec() -> None:
    bus, chip, _ = make_bus()
    driver = driver_on(bus)
    bus.enable_pec()
    driver.set_config(0x5A)
    want_pec = crc8_smbus(bytes((ADDR << 1, 0x01, 0x5A)))
    assert_wire(chip, [W(0x01, 0x5A, want_pec)])  # appended to the write
    # A read asks for one more byte and checks it over both address bytes and the data.
    chip.wire.clear()
    chip.regs[0x30] = 0x77
    chip.regs[0x31] = crc8_smbus(bytes((ADDR << 1, 0x30, ADDR << 1 | 1, 0x77)))
    assert bus.read_byte_data(ADDR, 0x30) == 0x77
    assert_wire(chip, [W(0x30), R(0x77, chip.regs[0x31])])
    # The simulated chips send no PEC: what follows the data fails the check, as on Linux.
    chip.regs[0x31] ^= 0xFF
    with pytest.raises(OSError) as info:
        bus.read_byte_data(ADDR, 0x30)
    assert_errno(info, errno.EBADMSG)
    # Neither I2C block calls nor i2c_rdwr carry PEC.
    chip.wire.clear()
    driver.write_table([1])
    assert driver.table(1) == [1]
    assert driver.raw_read(0x40, 1) == b"\x01"
    assert_wire(chip, [W(0x40, 1), W(0x40), R(1), W(0x40), R(1)])
    bus.enable_pec(False)
    chip.wire.clear()
    driver.set_config(0x5A)
    assert_wire(chip, [W(0x01, 0x5A)])


def test_smbus_pec() -> None:
    bus, chip, _ = make_bus(I2C_GPIO)
    assert bus.pec == 0, "PEC starts off"
    bus.pec = 1
    assert bus.pec == 1
    # A block read with PEC: count, data, PEC, all in one read message.
    chip.regs[0x20:0x23] = b"\x02hi"
    chip.regs[0x23] = crc8_smbus(bytes((ADDR << 1, 0x20, ADDR << 1 | 1)) + b"\x02hi")
    assert bus.read_block_data(ADDR, 0x20) == list(b"hi")
    assert_wire(chip, [W(0x20), R(2), R(*b"hi", chip.regs[0x23])])
    bus.close()
    assert bus.pec == 0, "closing forgets PEC, as smbus2 does"


def test_smbus_close() -> None:
    bus, chip, _ = make_bus()
    bus.close()
    bus.close()  # closing twice is harmless, as in smbus2
    for call in (lambda: bus.read_byte(ADDR), lambda: bus.i2c_rdwr(i2c_msg.read(ADDR, 1))):
        with pytest.raises(TypeError, match="after close"):
            call()  # smbus2 calls ioctl on fd None, which raises TypeError
    with pytest.raises(TypeError):
        bus.enable_pec()
    assert_wire(chip, [])
    bus.writeto(ADDR, b"\x01")  # the busio handle is another open file: still usable
    assert_wire(chip, [W(1)])


def test_smbus_open() -> None:
    bus, chip, _ = make_bus()
    bus.enable_pec()
    bus.close()
    bus.open(1)
    assert bus.pec == 0, "a new file descriptor starts without PEC"
    bus.write_byte(ADDR, 0x11)
    bus.open("/dev/i2c-1")
    bus.write_byte(ADDR, 0x12)
    assert_wire(chip, [W(0x11), W(0x12)])
    with pytest.raises(TypeError, match="Unexpected type"):
        bus.open(1.5)  # type: ignore[arg-type]


def test_smbus_calls_check_the_address_like_i2c_slave() -> None:
    bus, chip, _ = make_bus()
    with pytest.raises(OSError) as info:
        bus.read_byte_data(0x80, 0)
    assert_errno(info, errno.EINVAL)  # i2cdev_ioctl(I2C_SLAVE): over 0x7f is EINVAL
    assert_wire(chip, [])


@ADAPTERS
def test_smbus_absent_address_errno(adapter: I2CAdapter) -> None:
    bus, _, _ = make_bus(adapter)
    with pytest.raises(OSError) as info:
        bus.read_word_data(ABSENT, 0)
    assert_errno(info, adapter.no_ack_errno)  # 121 on the Pi, 6 on i2c-gpio
    assert "0x50" in str(info.value) and "test-bus" in str(info.value), str(info.value)


def test_context_manager_ends_both_handles() -> None:
    with SimI2CBus("cm-bus") as bus:
        bus.attach(FakeSMBusChip())
        driver_on(bus).set_config(1)
        bus.writeto(ADDR, b"\x02")
    with pytest.raises(TypeError):
        bus.write_byte(ADDR, 0)  # smbus2: __exit__ closes
    with pytest.raises(AttributeError):
        bus.writeto(ADDR, b"")  # Blinka: __exit__ deinits


# --- busio.I2C (Blinka): one test per method -----------------------------------------------------


def test_busio_try_lock() -> None:
    bus, _, _ = make_bus()
    assert bus.try_lock() is True
    assert bus.try_lock() is False, "a taken lock must not be taken twice"
    bus.unlock()
    assert bus.try_lock() is True


def test_busio_unlock() -> None:
    bus, chip, _ = make_bus()
    bus.unlock()  # releasing a free lock does nothing, as in Blinka
    assert bus.try_lock() is True
    bus.unlock()
    assert bus.try_lock() is True, "unlock must free the lock"
    bus.unlock()
    bus.writeto(ADDR, b"\x01")  # Blinka lets transfers run without the lock
    with I2CDevice(bus, ADDR) as device:  # adafruit_bus_device holds it around each transfer
        assert bus.try_lock() is False
        device.write(b"\x02")
    assert bus.try_lock() is True, "adafruit_bus_device must release the lock"
    assert_wire(chip, [W(1), W(), W(2)])  # W() is I2CDevice's probe


def test_busio_scan() -> None:
    bus, _, calls = make_bus()
    bus.attach(FakeSMBusChip(0x76))
    assert bus.scan() == [ADDR, 0x76]
    assert len(calls) == 1, f"want one before_access for the whole scan, got {len(calls)}"


def test_busio_writeto() -> None:
    bus, chip, calls = make_bus()
    bus.writeto(ADDR, bytearray(b"\x00\x10\x20\x30\x40"), start=1, end=4)
    assert_wire(chip, [W(0x10, 0x20, 0x30)])
    assert_one_transaction(bus, calls)
    bus.writeto(ADDR, memoryview(b"\x50\x51"), start=1)
    bus.writeto(ADDR, "\xe9a")  # Blinka sends a str as its code points, not as UTF-8
    assert chip.wire[1:] == [W(0x51), W(0xE9, 0x61)], f"got {chip.wire[1:]}"
    with pytest.raises(OSError) as info:
        bus.writeto(ABSENT, b"")
    assert_errno(info, errno.EREMOTEIO)


def test_busio_readfrom_into() -> None:
    bus, chip, calls = make_bus()
    chip.pointer = 0x10
    buf = bytearray(5)
    bus.readfrom_into(ADDR, buf, start=1, end=3)
    assert buf == b"\x00\x10\x11\x00\x00", f"got {buf.hex()}"
    assert_wire(chip, [R(0x10, 0x11)])
    assert_one_transaction(bus, calls)
    bus.readfrom_into(ADDR, buf, start=-2)  # slice rules, as Blinka's memoryview slicing
    assert buf == b"\x00\x10\x11\x12\x13", f"got {buf.hex()}"
    bus.readfrom_into(ADDR, buf, end=99)  # an end past the buffer fills it, never grows it
    assert len(buf) == 5 and buf == b"\x14\x15\x16\x17\x18", f"got {buf.hex()}"


def test_busio_writeto_then_readfrom() -> None:
    bus, chip, calls = make_bus()
    out = bytearray(b"\xee\x20\xee")
    into = bytearray(4)
    bus.writeto_then_readfrom(ADDR, out, into, out_start=1, out_end=2, in_start=1, in_end=3)
    assert into == b"\x00\x20\x21\x00", f"got {into.hex()}"
    assert_wire(chip, [W(0x20), R(0x20, 0x21)])
    assert_one_transaction(bus, calls)  # write, repeated start, read
    bus.writeto_then_readfrom(ADDR, b"\x30", into, stop=True)  # Blinka: a STOP between
    assert into == b"\x30\x31\x32\x33", f"got {into.hex()}"
    got = (bus.stats[ADDR].transactions, len(calls))
    assert got == (3, 3), f"want the stop=True call as two transactions, got {got}"


def test_busio_deinit() -> None:
    bus, chip, _ = make_bus()
    bus.deinit()
    calls: list[Callable[[], object]] = [
        bus.scan,
        lambda: bus.writeto(ADDR, b""),
        lambda: bus.readfrom_into(ADDR, bytearray(1)),
        lambda: bus.writeto_then_readfrom(ADDR, b"\x00", bytearray(1)),
    ]
    for call in calls:
        with pytest.raises(AttributeError, match="after deinit"):
            call()
    assert_wire(chip, [])
    assert bus.try_lock() is True, "the lock outlives deinit, as Blinka's Lockable flag does"
    assert bus.read_byte(ADDR) == 0, "the smbus2 handle is another open file: still usable"


def test_busio_init() -> None:
    bus, chip, _ = make_bus()
    bus.deinit()
    bus.init(None, None, 400_000)
    bus.writeto(ADDR, b"\x05")
    assert_wire(chip, [W(5)])
