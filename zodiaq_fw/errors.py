"""The firmware's one error tree.

Foreign errors (OSError from a bus, serial.SerialException, yaml.YAMLError) are translated at the
seam with ``raise ... from err``; messages name the part, the bus and the address.
"""


class ZodiaqError(Exception):
    """Base of every error the firmware raises on purpose."""


class ConfigError(ZodiaqError, ValueError):
    """A config file is unreadable or invalid; the message is one line naming the key path."""


class HardwareError(ZodiaqError):
    """A part misbehaved or is missing."""


class DeviceNotFoundError(HardwareError):
    """A part does not answer at its address (or its device path does not exist)."""


class SensorReadError(HardwareError):
    """A sensor answered, but with data that cannot be trusted (CRC, range, timeout)."""


class ActuatorWriteError(HardwareError):
    """A write to an actuator failed."""


class LinkError(ZodiaqError):
    """Acoustic link failure."""


class FrameError(LinkError, ValueError):
    """A received frame is malformed (length, type, field)."""


class AuthError(LinkError):
    """A frame failed authentication or replay protection, or the key is unusable."""
