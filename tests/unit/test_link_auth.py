"""Frame tags and the replay guard: a number runs once, each fresh attempt is answered once."""

from __future__ import annotations

import hashlib
import hmac
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from zodiaq_fw.link.auth import (
    BROADCAST,
    History,
    ReplayGuard,
    Verdict,
    completes_pair,
    compute_tag,
    make_seq,
    split_seq,
    tag_ok,
)
from zodiaq_fw.link.commands import NakReason
from zodiaq_fw.link.keyfile import SequenceStore

KEY = bytes(range(32))
ADDR = 7


def test_tag_is_truncated_hmac_sha256_over_address_and_message() -> None:
    # RFC 4231 test case 2: HMAC-SHA256("Jefe", "what do ya want for nothing?") = 5bdcc146...;
    # the robot address 0x77 is the "w".
    got = compute_tag(b"Jefe", 0x77, b"hat do ya want for nothing?")
    assert got == bytes.fromhex("5bdcc146"), f"want 5bdcc146, got {got.hex()}"


def test_broadcast_tag_is_over_the_two_byte_prefix() -> None:
    got = compute_tag(KEY, BROADCAST, b"\x84abc")
    want = hmac.new(KEY, b"\x01\x00\x84abc", hashlib.sha256).digest()[:4]
    assert got == want, f"want {want.hex()}, got {got.hex()}"
    assert got != compute_tag(KEY, 1, b"\x84abc") and got != compute_tag(KEY, 0, b"\x84abc")


def test_tag_ok_accepts_only_the_right_tag() -> None:
    tag = compute_tag(KEY, ADDR, b"abc")
    assert tag_ok(KEY, ADDR, b"abc", tag)
    assert not tag_ok(KEY, ADDR, b"abd", tag)
    assert not tag_ok(KEY, ADDR + 1, b"abc", tag)
    assert not tag_ok(KEY, BROADCAST, b"abc", tag)
    assert not tag_ok(KEY, ADDR, b"abc", tag[:3])
    assert not tag_ok(KEY, ADDR, b"abc", bytes(a ^ b for a, b in zip(tag, b"\x00\x00\x00\x01")))


@pytest.mark.parametrize("address", [-1, 0x101, 0x1FF])  # 0x100 is BROADCAST
def test_tag_refuses_addresses_outside_both_domains(address: int) -> None:
    with pytest.raises(ValueError, match="robot address"):
        compute_tag(KEY, address, b"abc")


def seq(number: int, attempt: int = 0) -> int:
    return make_seq(number, attempt)


def test_a_number_runs_once_and_each_fresh_attempt_is_a_retry() -> None:
    guard = ReplayGuard(last_seq=0)
    assert guard.check(seq(1)) is Verdict.NEW
    guard.accept_new(seq(1), None)
    assert (guard.last_seq, guard.last_number) == (seq(1), 1)
    assert guard.check(seq(1)) is Verdict.STALE, "the same transmission again: a replay"
    assert guard.check(seq(1, 1)) is Verdict.RETRY
    assert guard.accept_retry(seq(1, 1)) is None, "a retry of an ACKed number gets an ACK"
    assert guard.check(seq(1, 1)) is Verdict.STALE and guard.check(seq(1, 0)) is Verdict.STALE
    assert guard.check(seq(1, 5)) is Verdict.RETRY, "lost attempts leave gaps; gaps are fine"
    guard.accept_retry(seq(1, 5))
    assert guard.check(seq(1, 3)) is Verdict.STALE, "an attempt below the newest seen"
    assert guard.check(seq(2)) is Verdict.NEW
    guard.accept_new(seq(2), None)
    for old in (seq(1, 15), seq(1, 6), seq(2, 0)):
        assert guard.check(old) is Verdict.STALE, f"seq {split_seq(old)}: want STALE"


def test_a_nak_is_the_answer_to_every_retry_of_its_number() -> None:
    guard = ReplayGuard(last_seq=0)
    guard.accept_new(seq(4), NakReason.OUT_OF_RANGE)
    got = [guard.accept_retry(seq(4, a)) for a in range(1, 16)]
    assert got == [NakReason.OUT_OF_RANGE] * 15, f"got {got}"
    assert guard.check(seq(4, 15)) is Verdict.STALE, "attempts are used up: the next is STALE"


def test_check_changes_nothing() -> None:
    guard = ReplayGuard(last_seq=seq(5))
    for _ in range(3):
        assert guard.check(seq(9)) is Verdict.NEW
    assert (guard.last_seq, guard.last_number) == (seq(5), 5)


def test_accept_refuses_what_check_does_not_allow() -> None:
    guard = ReplayGuard(last_seq=0)
    guard.accept_new(seq(5), None)
    with pytest.raises(ValueError, match="not a new number"):
        guard.accept_new(seq(5, 1), None)
    with pytest.raises(ValueError, match="not a retry"):
        guard.accept_retry(seq(5, 0))
    with pytest.raises(ValueError, match="not a retry"):
        guard.accept_retry(seq(6, 0))
    with pytest.raises(ValueError):
        ReplayGuard(last_seq=-1)


def test_history_marks_executed_numbers_and_the_ones_never_heard() -> None:
    guard = ReplayGuard(last_seq=0)
    guard.accept_new(seq(1), None)
    assert guard.history(1) == History(0, 0), "nothing before number 1 exists"
    guard.accept_new(seq(2), NakReason.BUSY)
    guard.accept_new(seq(3), None)
    # 5 and 4 never arrived; 3 ACK, 2 NAK, 1 ACK.
    guard.accept_new(seq(6), None)
    got = guard.history(6)
    assert got == History(executed=0b10100, known=5), f"got {got}"
    assert [got.executed_number(6, n) for n in range(0, 7)] == [
        None, True, False, True, False, False, None
    ]  # fmt: skip
    assert got.last_executed(6) == 3
    guard.accept_retry(seq(6, 1))
    assert guard.history(6) == got, "a retry changes no history"
    guard.accept_new(seq(20), None)
    assert guard.history(20) == History(0, 8), "12..19 never heard: known, not executed"


def test_history_only_for_the_last_number() -> None:
    guard = ReplayGuard(last_seq=0)
    guard.accept_new(seq(3), None)
    with pytest.raises(ValueError, match="only the last number 3"):
        guard.history(2)


def test_after_a_restart_the_stored_number_is_stale_and_its_past_unknown(tmp_path: Path) -> None:
    store = SequenceStore(tmp_path / "link.seq")
    guard = ReplayGuard(store.load())
    for number in (1, 2, 3):
        assert guard.check(seq(number)) is Verdict.NEW
        store.save(seq(number))  # persist before acting
        guard.accept_new(seq(number), None)
    guard.accept_retry(seq(3, 1))  # not persisted

    rebooted = ReplayGuard(SequenceStore(tmp_path / "link.seq").load())
    assert (rebooted.last_seq, rebooted.last_number) == (seq(3), 3)
    # Its verdict on 3 is gone, so even a fresh attempt at 3 must not be answered or run.
    for old in (seq(1), seq(2, 4), seq(3), seq(3, 1), seq(3, 2), seq(3, 15)):
        got = rebooted.check(old)
        assert got is Verdict.STALE, f"{split_seq(old)} after restart: want STALE, got {got}"
    rebooted.accept_new(seq(4), None)
    assert rebooted.history(4) == History(0, 0), "3 and below: no record since the start"
    rebooted.accept_new(seq(6), None)
    history = rebooted.history(6)
    assert history == History(executed=0b10, known=2), f"want 4 run, 5 not, got {history}"
    assert history.executed_number(6, 3) is None


EVENTS = st.lists(
    st.tuples(st.integers(1, 12), st.integers(0, 15), st.sampled_from([None, NakReason.BUSY])),
    max_size=80,
)


@given(st.integers(0, 5), EVENTS)
def test_any_interleaving_runs_each_number_once_and_answers_each_seq_once(
    start_number: int, events: list[tuple[int, int, NakReason | None]]
) -> None:
    """Robot loop against new numbers, retries, replays and duplicates in any order.

    Checks against a model: numbers run at most once and in increasing order, after the stored
    one; answered seqs strictly increase (so each is answered once); a retry's answer is its
    number's first verdict; the history is the record of what ran since the start.
    """
    start_seq = seq(start_number, 3) if start_number else 0
    guard = ReplayGuard(start_seq)
    verdicts: dict[int, NakReason | None] = {}
    answered: list[int] = []
    for number, attempt, reason in events:
        s = seq(number, attempt)
        match guard.check(s):
            case Verdict.NEW:
                guard.accept_new(s, reason)
                verdicts[number] = reason
            case Verdict.RETRY:
                got = guard.accept_retry(s)
                assert got == verdicts[number], f"{number}: retry answered {got!r}"
            case Verdict.STALE:
                continue
        answered.append(s)
        history = guard.history(number)
        for n in range(number - 8, number):
            want = None if n <= start_number else n in verdicts and verdicts[n] is None
            assert history.executed_number(number, n) == want, f"reply to {number}, number {n}"
    assert answered == sorted(set(answered)), f"want strictly increasing, got {answered}"
    ran = list(verdicts)
    assert ran == sorted(ran) and all(n > start_number for n in ran), f"ran {ran}"


def test_completes_pair_only_for_the_odd_copy_right_after_its_even_one() -> None:
    assert completes_pair(make_seq(4, 2), make_seq(4, 3))
    assert not completes_pair(make_seq(4, 1), make_seq(4, 2)), "an odd frame is no pair's copy"
    assert not completes_pair(make_seq(4, 2), make_seq(4, 5)), "another attempt's odd copy"
    assert not completes_pair(make_seq(4, 2), make_seq(5, 3)), "another command's"
    assert not completes_pair(make_seq(4, 2), make_seq(4, 2)), "the same frame twice"
