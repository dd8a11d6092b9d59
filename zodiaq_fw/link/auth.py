"""Authentication of link frames: truncated HMAC-SHA256 tags, the sequence number and replay guard.

Anyone with a modem can listen to and transmit on the acoustic channel, so every frame, command or
reply, ends in tag = HMAC-SHA256(key, prefix || frame without its tag)[:4]. For a unicast frame
the prefix is the robot's address (one byte, known to both sides, never sent), so a frame for one
robot is useless to another sharing the key. The emergency broadcast (a SURFACE for every robot
holding the key) uses robot_address = BROADCAST, whose prefix is the two bytes 0x01 0x00. The two
domains cannot meet: every frame starts with its header byte, which is >= 0x80 in link version 2,
so a unicast MAC input is [address][>= 0x80]... and a broadcast one [0x01][0x00][>= 0x80]...;
no byte string is both. The header (direction bit included) is inside the MAC so a reply can
never pass for a command. A 32-bit tag costs a forger ~2^31 attempts on average; at one 8-byte
frame per 0.405 s of air time that is ~27 years of continuous transmission, and each failed
attempt is dropped silently.

Freshness comes from the 24-bit sequence number, seq = number << ATTEMPT_BITS | attempt: each
command gets the next command number (1..NUMBER_MAX per key), and each transmission of it the next
attempt number (0..MAX_ATTEMPTS-1), so no two transmissions are the same frame. ReplayGuard
executes a number once, answers each fresh attempt at it once, and stays silent for everything
else; the robot persists the seq of each new number (keyfile.SequenceStore) before acting on it.
Its record of recent numbers is what a reply's History reports.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass
from enum import Enum

from zodiaq_fw.link.commands import NakReason

KEY_LEN = 32
TAG_LEN = 4
BROADCAST = 0x100  # robot_address of the emergency broadcast's tag domain
_BROADCAST_PREFIX = b"\x01\x00"

SEQ_LEN = 3  # bytes on the air
SEQ_MAX = (1 << (8 * SEQ_LEN)) - 1
ATTEMPT_BITS = 5  # 32 transmissions per command: 16 attempts of a copy and an acknowledged frame
MAX_ATTEMPTS = 1 << ATTEMPT_BITS
NUMBER_MAX = SEQ_MAX >> ATTEMPT_BITS  # 524,287 commands per key
HISTORY_DEPTH = 8  # command numbers before its own that a reply reports on


def _mac_prefix(robot_address: int) -> bytes:
    if robot_address == BROADCAST:
        return _BROADCAST_PREFIX
    if not 0 <= robot_address <= 0xFF:
        raise ValueError(f"robot address {robot_address} outside 0..255 (or BROADCAST)")
    return bytes((robot_address,))


def compute_tag(key: bytes, robot_address: int, message: bytes) -> bytes:
    """The TAG_LEN-byte tag of message (a frame without its tag) for robot_address or BROADCAST."""
    return hmac.digest(key, _mac_prefix(robot_address) + message, hashlib.sha256)[:TAG_LEN]


def tag_ok(key: bytes, robot_address: int, message: bytes, tag: bytes) -> bool:
    """Whether tag authenticates message; constant time, so timing reveals no tag prefix."""
    return hmac.compare_digest(compute_tag(key, robot_address, message), tag)


def make_seq(number: int, attempt: int) -> int:
    """The seq of transmission `attempt` (0..MAX_ATTEMPTS-1) of command `number` (1..NUMBER_MAX)."""
    if not 1 <= number <= NUMBER_MAX:
        raise ValueError(f"command number {number} outside 1..{NUMBER_MAX} (exhausted: new key)")
    if not 0 <= attempt < MAX_ATTEMPTS:
        raise ValueError(f"attempt {attempt} outside 0..{MAX_ATTEMPTS - 1}")
    return number << ATTEMPT_BITS | attempt


def split_seq(seq: int) -> tuple[int, int]:
    """(number, attempt) of seq."""
    return seq >> ATTEMPT_BITS, seq & (MAX_ATTEMPTS - 1)


def completes_pair(copy_seq: int, seq: int) -> bool:
    """Whether seq is the acknowledged (odd) copy that follows copy_seq, the unacknowledged (even)
    copy of the same pair (docs/link.md section 3): both frames of one attempt."""
    copy_number, copy_attempt = split_seq(copy_seq)
    number, attempt = split_seq(seq)
    return number == copy_number and copy_attempt % 2 == 0 and attempt == copy_attempt + 1


@dataclass(frozen=True)
class History:
    """What the robot did with the HISTORY_DEPTH command numbers before a reply's own number n.

    Bit k of `executed` is set when the robot executed (answered ACK to) number n-1-k. `known`
    (0..8) says how many of n-1 .. n-known the robot has a record of: none below 1, none at or
    below the number it loaded from its SequenceStore at start. Bits at or beyond `known` are 0.
    A number the robot never heard of inside the window is known and not executed.
    """

    executed: int = 0
    known: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.known <= HISTORY_DEPTH:
            raise ValueError(f"History: known {self.known} outside 0..{HISTORY_DEPTH}")
        if not 0 <= self.executed < 1 << self.known:
            raise ValueError(
                f"History: executed mask {self.executed:#04x} has bits beyond known {self.known}"
            )

    def executed_number(self, reply_number: int, number: int) -> bool | None:
        """Whether number was executed, per a reply to reply_number; None outside the window."""
        k = reply_number - 1 - number
        if not 0 <= k < self.known:
            return None
        return bool(self.executed >> k & 1)

    def last_executed(self, reply_number: int) -> int | None:
        """The newest number before reply_number that was executed, if inside the window.

        This is how a reply carries "the id of the last executed command": its own number when it
        is an ACK, otherwise this (None: nothing in the known window was executed).
        """
        if self.executed == 0:
            return None
        lowest_bit = (self.executed & -self.executed).bit_length() - 1
        return reply_number - 1 - lowest_bit


class Verdict(Enum):
    NEW = "new"  # a number above the last: persist the seq, execute, accept_new()
    RETRY = "retry"  # a fresh attempt at the last number: answer accept_retry()'s verdict again
    STALE = "stale"  # older number or attempt (replay, duplicate, retry across a restart): silence


class ReplayGuard:
    """Execute-once, answer-once bookkeeping for authenticated command frames. Pure.

    Use on the robot, after decode_command() has checked the tag:
    NEW -> SequenceStore.save(seq), execute, accept_new(seq, nak reason or None), reply;
    saving before acting means a reboot can never execute a number twice.
    RETRY -> accept_retry(seq) (not persisted), reply with the verdict it returns.
    STALE -> nothing. Each seq is answered at most once, as last_seq only grows.
    After a start from a stored seq the verdict of its number is unknown, so further attempts at
    that number are STALE (the surface then moves to a new number).
    """

    def __init__(self, last_seq: int) -> None:
        if not 0 <= last_seq <= SEQ_MAX:
            raise ValueError(f"ReplayGuard: last_seq {last_seq} outside 0..{SEQ_MAX}")
        self._last_seq = last_seq
        self._last_number, _ = split_seq(last_seq)
        self._floor = self._last_number  # nothing known at or below it
        self._verdict_known = False  # the verdict of the number loaded at start is not stored
        self._verdict: NakReason | None = None
        self._executed = 0  # bit k: number last_number - k was executed (k = 0..HISTORY_DEPTH)

    @property
    def last_seq(self) -> int:
        """The highest seq accepted (0: none yet)."""
        return self._last_seq

    @property
    def last_number(self) -> int:
        return self._last_number

    def check(self, seq: int) -> Verdict:
        """Classify an authenticated frame with sequence number seq; changes nothing."""
        number, _ = split_seq(seq)
        if number > self._last_number:
            return Verdict.NEW
        if number == self._last_number and seq > self._last_seq and self._verdict_known:
            return Verdict.RETRY
        return Verdict.STALE

    def accept_new(self, seq: int, reason: NakReason | None) -> None:
        """Record a NEW seq's number as answered with reason (None: ACK, i.e. executed)."""
        if self.check(seq) is not Verdict.NEW:
            raise ValueError(f"ReplayGuard: seq {seq} is not a new number (last {self._last_seq})")
        number, _ = split_seq(seq)
        shift = min(number - self._last_number, HISTORY_DEPTH + 1)
        window = (1 << (HISTORY_DEPTH + 1)) - 1
        self._executed = (self._executed << shift | int(reason is None)) & window
        self._last_seq, self._last_number = seq, number
        self._verdict_known, self._verdict = True, reason

    def accept_retry(self, seq: int) -> NakReason | None:
        """Record a RETRY seq as answered; returns the number's verdict (None: ACK) to answer."""
        if self.check(seq) is not Verdict.RETRY:
            raise ValueError(f"ReplayGuard: seq {seq} is not a retry (last {self._last_seq})")
        self._last_seq = seq
        return self._verdict

    def history(self, number: int) -> History:
        """The History for a reply to number (the last number accepted)."""
        if number != self._last_number or number < 1:
            raise ValueError(
                f"ReplayGuard: history of {number}; only the last number {self._last_number}"
            )
        known = max(0, min(HISTORY_DEPTH, number - 1 - self._floor))
        return History(self._executed >> 1 & ((1 << known) - 1), known)
