"""An attacker in the water: a modem of the same kind, hearing everything, transmitting at will.

It replays every command frame the surface station has put in the water so far (`replay`:
`count` passes over them), or the latest one `count` times (`replay_last`), or sends frames
shaped like commands with random tags (and sequence numbers above anything seen), or random
bytes. It transmits them as plain unicasts (`$U`) to the robot, one after another, each taking
its air time on the channel as any modem's.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

import numpy as np

from hw_sim.acoustic import AcousticChannel, packet_air_time_s
from hw_sim.modem import SimNanomodem
from zodiaq_fw.link import frames
from zodiaq_fw.link.commands import CommandId

# Between two transmissions: the modem's local ack and scheduling slack (s); the command's own
# bytes take their serial time on top.
_GUARD_S = 0.06


@dataclass
class Attacker:
    modem: SimNanomodem
    channel: AcousticChannel
    victim_address: int
    listen_address: int  # whose transmissions it copies (the surface station)
    rng: np.random.Generator
    sent: list[bytes] = field(default_factory=list)
    done_s: float | None = None  # when its last transmission left the water
    _turn: asyncio.Lock = field(default_factory=asyncio.Lock)  # one attack after another

    def heard_frames(self) -> list[bytes]:
        """Data packets the surface station put in the water (the channel keeps the last 1000)."""
        return [
            t.packet.payload
            for t in self.channel.log
            if t.sender == self.listen_address and t.packet.payload
        ]

    def _frames(self, attack: str, count: int) -> list[bytes]:
        if attack == "replay":
            heard = self.heard_frames()
            return [heard[i % len(heard)] for i in range(count * len(heard))] if heard else []
        if attack == "replay_last":
            heard = self.heard_frames()
            return [heard[-1]] * count if heard else []
        if attack == "forge":
            forged = []
            for _ in range(count):
                # This link version, the command direction, a real command id.
                header = frames.VERSION << 6 | int(self.rng.integers(1, len(CommandId) + 1))
                seq = int(self.rng.integers(1 << 20, 1 << 24)).to_bytes(3, "big")
                body = self.rng.integers(
                    0, 256, int(self.rng.integers(0, 7)), dtype=np.uint8
                ).tobytes()
                tag = self.rng.integers(0, 256, 4, dtype=np.uint8).tobytes()
                forged.append(bytes([header]) + seq + body + tag)
            return forged
        return [
            self.rng.integers(0, 256, int(self.rng.integers(2, 65)), dtype=np.uint8).tobytes()
            for _ in range(count)
        ]

    async def run(self, attack: str, count: int) -> None:
        """Transmit the attack's frames back to back (replay: `count` passes over all heard).

        Attacks started while one runs wait for it: the attacker has one modem.
        """
        async with self._turn:
            for frame in self._frames(attack, count):
                command = b"$U%03d%02d" % (self.victim_address, len(frame)) + frame
                self.modem.write(command)
                self.modem.read_available()  # its local acks are of no interest
                self.sent.append(frame)
                serial_s = len(command) * self.modem.byte_time_s
                await asyncio.sleep(serial_s + packet_air_time_s("unicast", len(frame)) + _GUARD_S)
            self.done_s = asyncio.get_running_loop().time()
