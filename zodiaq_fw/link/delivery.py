"""The console's delivery policy: which command goes next, when to retry, and how each one ends.

Pure: times come as arguments, the caller transmits (tools/surface.py SurfaceClient).

Queue. Every operator command becomes an Order. Urgent ones (commands.URGENT_IDS: stop, surface,
hold, clear, mission abort) go before everything else and preempt an order being retried; then
the rest in the order typed; a status poll goes last. A newer order supersedes the live orders of
the groups it names (registry.py: stop/surface/hold supersede every motion group, a depth
command an older depth command, ...), and any command supersedes a status poll, since every
reply carries the status (so does a newer poll, one that went unanswered).

Numbers. An order gets a link command number when it is first transmitted, so numbers go out in
increasing order and the robot, which executes a number once and never one below the newest it
has seen, can never be handed an old intent. Each transmission is a fresh attempt number under
it (frames.make_seq). An order that was preempted after transmitting may have been executed: it
waits until a reply's history (frames.History) tells whether the robot executed its number; if
not, it is sent again under a new number, so nothing is ever executed twice.

Endings. EXECUTED (ACK, or a later reply's history says so), REFUSED (NAK with the reason),
UNKNOWN (no reply after every attempt; a later reply may still settle it: then EXECUTED or
NOT_EXECUTED), SUPERSEDED (a newer command replaced it; `executed` tells what the robot did when
it is known).

Retry timing (RetryTimer): the reply timeout follows the measured round trip from the modem's
acknowledgement to the robot's reply, as TCP's does (RFC 6298: SRTT + 4 RTTVAR; a lost acoustic
packet is noise, not congestion, so the timeout itself does not grow); before each retransmission
a random pause that doubles per failure (backoff) keeps two stations that collided from retrying
in step.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from enum import Enum

from zodiaq_fw.link import frames
from zodiaq_fw.link.commands import Command, NakReason, StatusCommand


class Outcome(Enum):
    QUEUED = "queued"  # not transmitted under its present number yet
    SENDING = "sending"  # being retried, or waiting to be settled after a preemption
    EXECUTED = "executed"
    REFUSED = "refused"
    UNKNOWN = "unknown"
    NOT_EXECUTED = "not executed"  # an UNKNOWN that a later reply settled
    SUPERSEDED = "superseded"

    @property
    def live(self) -> bool:
        return self in (Outcome.QUEUED, Outcome.SENDING)


# Attempts one command number holds: each takes two attempt numbers (Dispatcher.start_attempt).
ATTEMPTS_PER_NUMBER = frames.MAX_ATTEMPTS // 2

# Priority classes, highest first.
_URGENT, _NORMAL, _POLL = 0, 1, 2


@dataclass(eq=False)
class Order:
    """One operator command and everything the console knows about its delivery."""

    ticket: int  # the console's own count, 1, 2, ...
    command: Command
    urgent: bool
    group: str | None
    supersedes: frozenset[str]
    broadcast: bool
    submitted_s: float
    internal: bool = False  # a status poll the console made up to settle an UNKNOWN
    outcome: Outcome = Outcome.QUEUED
    numbers: list[int] = field(default_factory=list)  # every number it was sent under
    next_attempt: int = 0  # attempt number of the next transmission under `number`
    attempts: int = 0  # console attempts (an urgent pair is one)
    attempts_here: int = 0  # of them under the present number
    transmissions: int = 0  # frames put in the water
    fails: int = 0  # consecutive attempts without a reply
    unacked: int = 0  # consecutive attempts the modem did not acknowledge
    broadcast_sent: bool = False  # an emergency broadcast copy went out (surface only)
    reply: frames.Reply | None = None
    executed: bool | None = None  # what the robot did, once known
    range_m: float | None = None  # latest one-way range from the modem's acknowledgement
    ended_s: float | None = None
    settled_by: int | None = None  # ticket of the order whose reply's history settled it
    awaiting_settlement: bool = False  # preempted after transmitting: did its number execute?
    settle_hopeless: bool = False  # the robot keeps no record of its numbers any more

    @property
    def priority(self) -> int:
        if self.urgent:
            return _URGENT
        return _POLL if isinstance(self.command, StatusCommand) else _NORMAL

    @property
    def number(self) -> int | None:
        """The link command number in use (the latest it was given)."""
        return self.numbers[-1] if self.numbers else None

    @property
    def reason(self) -> NakReason | None:
        return None if self.reply is None else self.reply.reason


class Dispatcher:
    """The queue of orders and their state machine (see the module docstring)."""

    def __init__(self, max_attempts: int) -> None:
        if not 1 <= max_attempts <= ATTEMPTS_PER_NUMBER:
            raise ValueError(f"max attempts {max_attempts} outside 1..{ATTEMPTS_PER_NUMBER}")
        self.max_attempts = max_attempts
        self.orders: list[Order] = []  # every order, in submission order
        self._by_number: dict[int, Order] = {}
        self._highest_sent = 0  # highest number transmitted

    # --- operator side ----------------------------------------------------------------------------

    def submit(
        self,
        command: Command,
        now_s: float,
        *,
        urgent: bool,
        group: str | None,
        supersedes: frozenset[str],
        broadcast: bool = False,
        internal: bool = False,
    ) -> tuple[Order, list[Order]]:
        """Queue a command; returns it and the live orders it superseded (now ended)."""
        order = Order(
            ticket=len(self.orders) + 1,
            command=command,
            urgent=urgent,
            group=group,
            supersedes=supersedes,
            broadcast=broadcast,
            submitted_s=now_s,
            internal=internal,
        )
        ended = []
        for old in self.orders:
            replaced = old.outcome.live and old.group is not None and old.group in supersedes
            # A poll asks for the status, which the newer command's reply carries too; a poll
            # that got no reply is answered by the newer one just as well.
            polled = old.priority == _POLL and (
                (old.outcome.live and not isinstance(command, StatusCommand))
                or old.outcome is Outcome.UNKNOWN
            )
            if replaced or polled:
                self._end(old, Outcome.SUPERSEDED, now_s)
                ended.append(old)
        self.orders.append(order)
        return order, ended

    def live(self) -> list[Order]:
        return [o for o in self.orders if o.outcome.live]

    def unsettled(self) -> list[Order]:
        """Orders waiting for a reply's history: UNKNOWN ones and those set aside."""
        return [
            o
            for o in self._unknown_execution()
            if o.outcome is Outcome.UNKNOWN or o.awaiting_settlement
        ]

    def _unknown_execution(self) -> list[Order]:
        """Transmitted orders whose execution is not known yet (and may still be learnt)."""
        return [
            o for o in self.orders if o.numbers and o.executed is None and not o.settle_hopeless
        ]

    # --- sender side ------------------------------------------------------------------------------

    def next_order(self) -> Order | None:
        """The order to transmit next: highest priority, then oldest; None when none can go."""
        ready = [o for o in self.live() if not o.awaiting_settlement]
        return min(ready, key=lambda o: (o.priority, o.ticket), default=None)

    def preempted(self, current: Order) -> bool:
        """Whether the sender should stop attempting `current` now."""
        if not current.outcome.live:
            return True
        best = self.next_order()
        return best is not None and best.priority < current.priority

    def needs_number(self, order: Order) -> bool:
        """Whether the next transmission of order needs a new command number.

        A number stays usable only while it is the newest one sent: the robot drops any number
        below the newest it has seen. (An order set aside for a newer number is resent only once
        a reply has settled that its old number was not executed.)
        """
        return order.number is None or order.number != self._highest_sent

    def attempts_left(self, order: Order) -> int:
        """Console attempts order may still make under its number."""
        return self.max_attempts - order.attempts_here

    def begin(self, order: Order, number: int) -> None:
        """order is sent from now on under the new command number `number`."""
        if number <= self._highest_sent:
            raise ValueError(f"number {number} is not above {self._highest_sent} already sent")
        order.next_attempt, order.attempts_here = 0, 0
        order.numbers.append(number)
        self._by_number[number] = order
        self._highest_sent = number

    def start_attempt(self, order: Order) -> None:
        """The sender begins one attempt of order: one frame, or a pair of copies.

        Attempt k of a number owns the attempt numbers 2k (the unacknowledged copy of a pair)
        and 2k + 1 (the acknowledged frame, and a lone frame), so the robot can tell a first copy
        from a last one and hold its reply to the first (command_link.py).
        """
        order.attempts += 1
        order.attempts_here += 1
        order.next_attempt += order.next_attempt % 2

    def take_attempt(self, order: Order, *, copy: bool = False) -> int:
        """The seq of order's next frame: the pair's first copy, or else the attempt's last."""
        if not copy and order.next_attempt % 2 == 0:
            order.next_attempt += 1
        number = order.number
        if number is None or order.next_attempt >= frames.MAX_ATTEMPTS:
            raise ValueError(f"order {order.ticket}: no attempt number left under its number")
        if not order.outcome.live:
            raise ValueError(f"order {order.ticket} is {order.outcome.value}: nothing to send")
        seq = frames.make_seq(number, order.next_attempt)
        order.next_attempt += 1
        order.transmissions += 1
        order.outcome = Outcome.SENDING
        return seq

    def attempt_failed(self, order: Order, now_s: float) -> bool:
        """An attempt ended without a reply; True when order has none left (now UNKNOWN)."""
        order.fails += 1
        if order.outcome.live and self.attempts_left(order) <= 0:
            self._end(order, Outcome.UNKNOWN, now_s)
            return True
        return False

    def give_up(self, order: Order, now_s: float) -> None:
        """No more attempts for order (an emergency broadcast goes once): UNKNOWN if still live."""
        if order.outcome.live:
            self._end(order, Outcome.UNKNOWN, now_s)

    def set_aside(self, order: Order) -> None:
        """The sender stopped attempting a live order for a more urgent one."""
        if order.outcome.live and order.number is not None and order.transmissions:
            order.awaiting_settlement = True

    # --- replies ----------------------------------------------------------------------------------

    def on_reply(self, reply: frames.Reply, now_s: float) -> list[Order]:
        """Take in an authentic reply; returns the orders whose state changed."""
        number, _ = frames.split_seq(reply.seq)
        changed: list[Order] = []
        own = self._by_number.get(number)
        if own is not None and own.executed is None:
            own.reply = reply
            own.executed = reply.ack
            own.awaiting_settlement = False
            if own.outcome.live or own.outcome is Outcome.UNKNOWN:
                self._end(own, Outcome.EXECUTED if reply.ack else Outcome.REFUSED, now_s)
            changed.append(own)
        for other in self._unknown_execution():
            if other is own:
                continue
            verdict = _executed_before(reply, number, other.numbers)
            if verdict is None:
                # Only a reply to a number of ours, about an order no longer being sent, can
                # show that the robot's record has moved past it for good.
                waiting = other.outcome is Outcome.UNKNOWN or other.awaiting_settlement
                if own is not None and waiting and _beyond_record(reply, number, other.numbers):
                    self._forget(other, now_s)
                    changed.append(other)
                continue
            witness = self._by_number.get(number)
            other.executed = verdict
            other.settled_by = None if witness is None else witness.ticket
            other.awaiting_settlement = False
            if other.outcome is Outcome.UNKNOWN:
                other.outcome = Outcome.EXECUTED if verdict else Outcome.NOT_EXECUTED
            elif other.outcome.live:
                if verdict:
                    self._end(other, Outcome.EXECUTED, now_s)
                else:
                    other.outcome = Outcome.QUEUED  # never acted on: send it again, new number
            changed.append(other)
        return changed

    def _forget(self, order: Order, now_s: float) -> None:
        """No reply can ever settle order (the robot's record has moved past its numbers, or
        it restarted): it stays UNKNOWN for good, and no poll is made for it."""
        order.settle_hopeless = True
        if order.outcome.live:
            self._end(order, Outcome.UNKNOWN, now_s)
        order.awaiting_settlement = False

    def _end(self, order: Order, outcome: Outcome, now_s: float) -> None:
        order.outcome = outcome
        order.ended_s = now_s
        if outcome is not Outcome.UNKNOWN:
            order.awaiting_settlement = False


def _beyond_record(reply: frames.Reply, reply_number: int, numbers: list[int]) -> bool:
    """Whether every one of numbers is older than the robot's record in reply (it only moves on:
    the window is the 8 numbers below the reply's, less after a restart)."""
    oldest_known = reply_number - reply.history.known
    return all(n < oldest_known for n in numbers)


def _executed_before(reply: frames.Reply, reply_number: int, numbers: list[int]) -> bool | None:
    """Whether the robot executed any of `numbers` (all below reply_number), from its history.

    True if one was executed; False only if every one of them is known and none was.
    """
    verdicts = [reply.history.executed_number(reply_number, n) for n in numbers if n < reply_number]
    if len(verdicts) < len(numbers) or not verdicts:
        return None  # a number at or above the reply's own: that reply is not a witness
    if any(v is True for v in verdicts):
        return True
    return False if all(v is False for v in verdicts) else None


# --- retry timing ---------------------------------------------------------------------------------

INITIAL_TIMEOUT_S = 3.0  # before any round trip was measured: a reply takes ~0.8 s after the ack
MIN_TIMEOUT_S = 1.0
MAX_TIMEOUT_S = 10.0
PAUSE_BASE_S = 0.5  # the random pause before a retransmission: up to this, doubling per failure
MAX_PAUSE_S = 4.0


@dataclass
class RetryTimer:
    """How long to wait for a reply after the modem's acknowledgement, and before a retry."""

    srtt_s: float | None = None
    rttvar_s: float = 0.0

    def sample(self, rtt_s: float) -> None:
        """A measured ack-to-reply time, s (only from a reply echoing the acknowledged seq)."""
        if not (math.isfinite(rtt_s) and rtt_s >= 0.0):
            return
        if self.srtt_s is None:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2
        else:
            self.rttvar_s = 0.75 * self.rttvar_s + 0.25 * abs(self.srtt_s - rtt_s)
            self.srtt_s = 0.875 * self.srtt_s + 0.125 * rtt_s

    @property
    def timeout_s(self) -> float:
        """The reply timeout for a first attempt, s."""
        if self.srtt_s is None:
            return INITIAL_TIMEOUT_S
        return min(max(self.srtt_s + 4.0 * self.rttvar_s, MIN_TIMEOUT_S), MAX_TIMEOUT_S)

    @staticmethod
    def pause_s(fails: int, rng: random.Random) -> float:
        """A random pause before the next retransmission, s."""
        return rng.uniform(0.0, min(PAUSE_BASE_S * 2.0 ** min(fails, 8), MAX_PAUSE_S))
