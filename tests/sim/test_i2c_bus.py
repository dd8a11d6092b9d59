"""SimI2CBus: both bus surfaces (busio and smbus2), absent addresses, stats, before_access.

tests/sim/test_i2c_surfaces.py covers every public method one by one, with the bytes on the wire.
"""

import errno

import pytest
from adafruit_bus_device.i2c_device import I2CDevice
from smbus2 import i2c_msg

from hw_sim.i2c_bus import I2C_GPIO, SimI2CBus


class FakeRegisterDevice:
    """A register-pointer chip: a write sets the pointer and stores the bytes after it."""

    def __init__(self, address: int) -> None:
        self.address = address
        self.regs = bytearray(range(256))
        self.pointer = 0
        self.writes: list[bytes] = []

    def i2c_write(self, data: bytes) -> None:
        self.writes.append(data)
        if data:
            self.pointer = data[0]
            for i, value in enumerate(data[1:]):
                self.regs[(self.pointer + i) & 0xFF] = value

    def i2c_read(self, n: int) -> bytes:
        out = bytes(self.regs[(self.pointer + i) & 0xFF] for i in range(n))
        self.pointer = (self.pointer + n) & 0xFF
        return out


class FakeBusyDevice:
    """A chip that NACKs everything."""

    def __init__(self, address: int) -> None:
        self.address = address

    def i2c_write(self, data: bytes) -> None:
        raise OSError(errno.EREMOTEIO, "busy")

    def i2c_read(self, n: int) -> bytes:
        raise OSError(errno.EREMOTEIO, "busy")


class FakeShortReadDevice(FakeRegisterDevice):
    """A buggy chip model that returns one byte too few."""

    def i2c_read(self, n: int) -> bytes:
        return bytes(n - 1)


@pytest.fixture
def bus_and_chip() -> tuple[SimI2CBus, FakeRegisterDevice]:
    bus = SimI2CBus("test-bus")
    chip = FakeRegisterDevice(0x40)
    bus.attach(chip)
    return bus, chip


ABSENT_CALLS = {
    "writeto": lambda bus: bus.writeto(0x50, b"\x01"),
    "readfrom_into": lambda bus: bus.readfrom_into(0x50, bytearray(2)),
    "writeto_then_readfrom": lambda bus: bus.writeto_then_readfrom(0x50, b"\x01", bytearray(1)),
    "i2c_rdwr": lambda bus: bus.i2c_rdwr(i2c_msg.write(0x50, [1]), i2c_msg.read(0x50, 1)),
    "write_byte": lambda bus: bus.write_byte(0x50, 1),
    "read_byte": lambda bus: bus.read_byte(0x50),
    "write_byte_data": lambda bus: bus.write_byte_data(0x50, 1, 2),
    "read_byte_data": lambda bus: bus.read_byte_data(0x50, 1),
    "read_i2c_block_data": lambda bus: bus.read_i2c_block_data(0x50, 1, 4),
    "write_i2c_block_data": lambda bus: bus.write_i2c_block_data(0x50, 1, [2, 3]),
    "write_quick": lambda bus: bus.write_quick(0x50),
    "read_word_data": lambda bus: bus.read_word_data(0x50, 1),
    "write_word_data": lambda bus: bus.write_word_data(0x50, 1, 0x0203),
    "process_call": lambda bus: bus.process_call(0x50, 1, 0x0203),
    "read_block_data": lambda bus: bus.read_block_data(0x50, 1),
    "write_block_data": lambda bus: bus.write_block_data(0x50, 1, [2, 3]),
    "block_process_call": lambda bus: bus.block_process_call(0x50, 1, [2, 3]),
}


@pytest.mark.parametrize("call", ABSENT_CALLS.values(), ids=ABSENT_CALLS.keys())
def test_absent_address_raises_remote_io_error(bus_and_chip, call) -> None:
    bus, _ = bus_and_chip
    with pytest.raises(OSError) as info:
        call(bus)
    assert info.value.errno == errno.EREMOTEIO, f"want errno EREMOTEIO, got {info.value.errno}"
    assert "0x50" in str(info.value) and "test-bus" in str(info.value), str(info.value)


@pytest.mark.parametrize("call", ABSENT_CALLS.values(), ids=ABSENT_CALLS.keys())
def test_absent_address_on_a_bit_banged_bus_is_enxio(call) -> None:
    # i2c-algo-bit's bit_doAddress returns -ENXIO where i2c-bcm2835 returns -EREMOTEIO.
    bus = SimI2CBus("gpio-bus", adapter=I2C_GPIO)
    with pytest.raises(OSError) as info:
        call(bus)
    assert info.value.errno == errno.ENXIO, f"want errno ENXIO (6), got {info.value.errno}"


def test_adafruit_probe_of_absent_device_fails_and_present_device_passes(bus_and_chip) -> None:
    bus, chip = bus_and_chip
    with pytest.raises(ValueError, match="No I2C device"):
        I2CDevice(bus, 0x51)
    I2CDevice(bus, 0x40)
    assert chip.writes == [b""], f"want one empty probe write, got {chip.writes}"


def test_busio_transfers_and_stats(bus_and_chip) -> None:
    bus, chip = bus_and_chip
    bus.writeto(0x40, bytearray(b"\x00\x10\x20\x30\x40"), start=1, end=4)  # [0x10, 0x20, 0x30]
    assert chip.regs[0x10:0x12] == b"\x20\x30", f"got {chip.regs[0x10:0x12].hex()}"
    buf = bytearray(4)
    bus.readfrom_into(0x40, buf, start=1, end=3)  # reads from the pointer the write set: 0x10
    assert buf == b"\x00\x20\x30\x00", f"got {buf.hex()}"
    stats = bus.stats[0x40]
    assert (stats.transactions, stats.bytes_written, stats.bytes_read) == (2, 3, 2), stats
    assert bus.total_bytes == 5, f"want 5 payload bytes, got {bus.total_bytes}"
    bus.reset_stats()
    assert (stats.transactions, stats.bytes_written, stats.bytes_read) == (0, 0, 0), stats
    assert bus.total_bytes == 0


def test_write_then_read_with_one_shared_buffer_is_one_transaction(bus_and_chip) -> None:
    # adafruit_register passes one bytearray as out and in, with slices.
    bus, chip = bus_and_chip
    buf = bytearray([0x20, 0xEE, 0xEE, 0xEE])
    bus.writeto_then_readfrom(0x40, buf, buf, out_end=1, in_start=1)
    assert chip.writes[-1] == b"\x20", f"want the out byte copied first, got {chip.writes[-1]!r}"
    assert buf == bytes([0x20, 0x20, 0x21, 0x22]), f"got {buf.hex()}"
    stats = bus.stats[0x40]
    assert (stats.transactions, stats.bytes_written, stats.bytes_read) == (1, 1, 3), stats


def test_smbus2_byte_and_block_calls(bus_and_chip) -> None:
    bus, chip = bus_and_chip
    bus.write_byte_data(0x40, 0x30, 0xAB)
    assert bus.read_byte_data(0x40, 0x30) == 0xAB
    bus.write_i2c_block_data(0x40, 0x31, [1, 2, 3])
    assert bus.read_i2c_block_data(0x40, 0x30, 4) == [0xAB, 1, 2, 3]
    bus.write_byte(0x40, 0x50)
    assert bus.read_byte(0x40) == 0x50
    stats = bus.stats[0x40]
    # writes: 2 + 1 + 4 + 1 + 1 = 9 bytes; reads: 1 + 4 + 1 = 6 bytes; 6 transactions
    assert (stats.transactions, stats.bytes_written, stats.bytes_read) == (6, 9, 6), stats
    with pytest.raises(ValueError):
        bus.read_i2c_block_data(0x40, 0, 33)  # smbus2's limit, kept so the Pi behaves the same
    with pytest.raises(ValueError):
        bus.write_i2c_block_data(0x40, 0, [0] * 33)


def test_smbus2_i2c_rdwr_fills_read_messages_in_one_transaction(bus_and_chip) -> None:
    bus, chip = bus_and_chip
    write = i2c_msg.write(0x40, [0x80])
    read = i2c_msg.read(0x40, 4)
    bus.i2c_rdwr(write, read)
    assert list(read) == [0x80, 0x81, 0x82, 0x83], f"got {list(read)}"
    assert bytes(read) == b"\x80\x81\x82\x83"
    assert chip.writes == [b"\x80"], chip.writes
    stats = bus.stats[0x40]
    assert (stats.transactions, stats.bytes_written, stats.bytes_read) == (1, 1, 4), stats


def test_before_access_runs_once_per_transaction(bus_and_chip) -> None:
    calls = []
    bus = SimI2CBus(before_access=lambda: calls.append(1))
    bus.attach(FakeRegisterDevice(0x40))
    bus.writeto(0x40, b"\x01")
    bus.writeto_then_readfrom(0x40, b"\x01", bytearray(2))
    bus.i2c_rdwr(i2c_msg.write(0x40, [1]), i2c_msg.read(0x40, 2))
    bus.read_i2c_block_data(0x40, 1, 2)
    with pytest.raises(OSError):
        bus.write_byte(0x41, 0)
    assert len(calls) == 5, f"want 5 calls (one per transaction), got {len(calls)}"


def test_nacked_transaction_is_counted_without_bytes() -> None:
    bus = SimI2CBus()
    bus.attach(FakeBusyDevice(0x22))
    with pytest.raises(OSError):
        bus.writeto(0x22, b"\x01\x02")
    stats = bus.stats[0x22]
    assert (stats.transactions, stats.bytes_written, stats.bytes_read) == (1, 0, 0), stats


def test_scan_lists_acknowledging_devices_only() -> None:
    bus = SimI2CBus()
    for chip in (FakeRegisterDevice(0x76), FakeRegisterDevice(0x28), FakeBusyDevice(0x44)):
        bus.attach(chip)
    assert bus.scan() == [0x28, 0x76], f"got {[hex(a) for a in bus.scan()]}"


def test_attach_detach_and_lock() -> None:
    bus = SimI2CBus()
    bus.attach(FakeRegisterDevice(0x60))
    with pytest.raises(ValueError, match="already taken"):
        bus.attach(FakeRegisterDevice(0x60))
    with pytest.raises(ValueError):
        bus.attach(FakeRegisterDevice(0x80))
    bus.detach(0x60)
    with pytest.raises(OSError):
        bus.writeto(0x60, b"")
    assert bus.try_lock() is True
    assert bus.try_lock() is False, "a taken lock must not be taken twice"
    bus.unlock()
    assert bus.try_lock() is True


def test_device_returning_wrong_length_is_a_loud_error() -> None:
    bus = SimI2CBus()
    bus.attach(FakeShortReadDevice(0x30))
    buf = bytearray(4)
    with pytest.raises(RuntimeError, match="returned 2 bytes, asked for 3"):
        bus.readfrom_into(0x30, buf, start=1)
    assert len(buf) == 4, "the caller's buffer must not be resized"


def test_one_transfer_to_several_chips_is_one_transaction_for_each() -> None:
    calls = []
    bus = SimI2CBus(before_access=lambda: calls.append(1))
    first, second = FakeRegisterDevice(0x40), FakeRegisterDevice(0x41)
    bus.attach(first)
    bus.attach(second)
    bus.i2c_rdwr(i2c_msg.write(0x40, [1]), i2c_msg.write(0x41, [2]), i2c_msg.write(0x40, [3]))
    got = (bus.stats[0x40].transactions, bus.stats[0x41].transactions, len(calls))
    assert got == (1, 1, 1), f"want one transaction per chip and one before_access, got {got}"
    assert (first.writes, second.writes) == ([b"\x01", b"\x03"], [b"\x02"])
