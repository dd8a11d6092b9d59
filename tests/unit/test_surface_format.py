"""The console's lines: an order's ending, the queue, and the range warning."""

from __future__ import annotations

import pytest

from zodiaq_fw.link import frames, registry
from zodiaq_fw.link.commands import (
    ClearCommand,
    DepthCommand,
    HeadingCommand,
    NakReason,
    ReportCommand,
    StatusCommand,
    ZeroDepthCommand,
)
from zodiaq_fw.link.delivery import Dispatcher, Order, Outcome
from zodiaq_fw.tools.surface_client import (
    SurfaceClient,
    format_report,
    format_status,
    order_line,
    queue_lines,
)

STATUS = frames.Status(depth_m=1.5, heading_deg=359.99, mode=1, failsafes=0, supply_v=12.04)


def order(cmd: object, outcome: Outcome, **fields: object) -> Order:
    entry = registry.entry_for(cmd)  # type: ignore[arg-type]
    o = Order(
        1,
        cmd,
        entry.urgent,
        entry.group,
        entry.supersedes,
        False,
        10.0,  # type: ignore[arg-type]
    )
    o.outcome = outcome
    for name, value in fields.items():
        setattr(o, name, value)
    return o


def test_executed_line_with_status_range_and_time() -> None:
    reply = frames.Reply(frames.make_seq(3, 1), True, None, STATUS)
    o = order(DepthCommand(1.5), Outcome.EXECUTED, reply=reply, range_m=14.22, ended_s=12.4)
    o.attempts = 1
    want = (
        "#1 depth 1.5 m: executed | depth 1.50 m heading 0.0 deg mode HOLD failsafes none "
        "supply 12.0 V | range 14.2 m | 1 attempt, 2.4 s"
    )
    assert order_line(o) == want, order_line(o)


def test_a_report_line_names_the_failed_motors_the_self_test_s_findings_and_the_shares() -> None:
    v = frames.MotorVerdict
    found = [(v.OK, 1.0)] * 12
    found[2], found[7], found[10] = (v.REVERSED, 1.0), (v.DEAD, 0.0), (v.WEAK, 0.6)
    report = frames.Report(frozenset({8, 5}), tuple(found), (1.0, 0.99, None), suspect=3)
    reply = frames.Reply(frames.make_seq(3, 1), True, None, STATUS, report=report)
    o = order(ReportCommand(), Outcome.EXECUTED, reply=reply, range_m=14.22, ended_s=12.4)
    want = (
        "failed M5 M8 selftest M3 reversed, M8 dead, M11 weak 0.60, the rest ok shares depth "
        "100 % heading 99 % planar unknown suspect M3"
    )
    assert format_report(report) == want
    assert f"supply 12.0 V | {want} | range 14.2 m" in order_line(o), order_line(o)
    assert format_report(frames.Report()) == (
        "failed none selftest not run shares depth unknown heading unknown planar unknown "
        "suspect none"
    )
    healthy = frames.Report(motors=((v.OK, 1.0),) * 12, shares=(1.0, 1.0, 1.0))
    assert "selftest all ok shares depth 100 % heading 100 % planar 100 %" in format_report(healthy)


def test_refused_line_names_the_reason() -> None:
    reply = frames.Reply(frames.make_seq(3, 1), False, NakReason.NOT_AT_SURFACE, STATUS)
    o = order(ZeroDepthCommand(), Outcome.REFUSED, reply=reply, ended_s=11.0, attempts=2)
    assert order_line(o).startswith("#1 zero-depth: refused (NAK NOT_AT_SURFACE) | depth 1.50 m")
    assert order_line(o).endswith("| range unknown | 2 attempts, 1.0 s")


def test_settled_and_warned_lines() -> None:
    o = order(HeadingCommand(90.0), Outcome.EXECUTED, settled_by=7, ended_s=30.0, attempts=16)
    line = order_line(o, "robot at 27.0 m of the 30 m acoustic range")
    assert "#1 heading 90 deg: executed (told by a later reply)" in line, line
    assert "| WARNING robot at 27.0 m of the 30 m acoustic range |" in line, line


@pytest.mark.parametrize(
    ("status", "want"),
    [
        (frames.Status(None, None, 0, 0, None), "depth unknown heading unknown mode IDLE"),
        (frames.Status(1.0, 10.0, 2, 0b11, 12.0), "mode SURFACE failsafes leak,over_temperature"),
        (frames.Status(1.0, 10.0, 4, 0x8000, 12.0), "mode MISSION failsafes none,0x8000"),
    ],
)
def test_status_line(status: frames.Status, want: str) -> None:
    got = format_status(status)
    assert want in got, f"want {want!r} in {got!r}"


def test_queue_lines_show_sending_order_and_state() -> None:
    d = Dispatcher(16)
    for cmd in (DepthCommand(1.5), StatusCommand(), ZeroDepthCommand(), ClearCommand()):
        e = registry.entry_for(cmd)
        d.submit(cmd, 0.0, urgent=e.urgent, group=e.group, supersedes=e.supersedes)
    lines = queue_lines(d)
    assert lines[0] == "> #4 clear urgent: queued", lines
    assert [line.split()[0 if i else 1] for i, line in enumerate(lines)] == ["#4", "#1", "#3"]
    assert queue_lines(Dispatcher(16)) == ["queue empty"]


def test_range_warning_from_80_percent_of_the_configured_range() -> None:
    client = SurfaceClient(None, 7, bytes(32), None, acoustic_range_m=30.0)  # type: ignore[arg-type]
    assert client.range_warning(23.9) is None
    assert client.range_warning(24.0) == "robot at 24.0 m of the 30 m acoustic range"
    assert client.range_warning(None) is None
    unset = SurfaceClient(None, 7, bytes(32), None)  # type: ignore[arg-type]
    assert unset.range_warning(1000.0) is None, "no configured range: no warning"
