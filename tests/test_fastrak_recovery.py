"""Fault classification and recovery of the reader against the emulator over a real pty: a vanished port is
reopened (never reset), a silent device is probed before any reset, a host-side configuration error is reported
at once. The emulator's self-test time is long here (30 s) so any ``^Y`` the reader sent would show as a long gap;
the bounds are generous (a busy machine), the exact seconds are in benchmarks/bench_recovery.py."""

from __future__ import annotations

import time

import pytest

from armnet.cli import main as cli_main
from armnet.fastrak.client import ConfigError, FastrakClient, PortLost
from armnet.fastrak.faults import parse_faults
from armnet.fastrak.frames import complete_frames
from armnet.fastrak.reader import FastrakReader
from conftest_fastrak import TRANSPORTS, device_elapsed, reencode, running_emulator, small_track, wait_for

ITEMS = (2, 11, 1)
FAST = dict(command_gap_s=0.005, watchdog_s=0.5, retry_delay_s=0.05)
LONG_SELF_TEST_S = 30.0  # device seconds: a ^Y would cost this long
STATIONS = (1, 2)


def record_until(reader, emu, after_s: float) -> list:
    """Drain until 10 complete frames came after device time ``after_s``."""
    records: list = []

    def done() -> bool:
        records.extend(reader.drain_records())
        later = [r for r in records if device_elapsed(emu, r.arrival_s) > after_s]
        return len(complete_frames(later, STATIONS)) >= 10

    wait_for(done, what=f"10 frames after device time {after_s} s")
    return records + reader.drain_records()


def first_after(records, emu, t: float) -> float:
    return min(device_elapsed(emu, r.arrival_s) for r in records if device_elapsed(emu, r.arrival_s) > t)


def assert_sent_and_kept(records, emu, binary: bool, fault_s: float) -> None:
    """Every record is one the emulator sent intact (in order), and all it sent before the fault are there."""
    sent = [(t, data) for t, _, data, intact in emu.sent_log if intact]
    got = [reencode(r, ITEMS, binary) for r in records]
    k = 0
    for data in got:
        while k < len(sent) and sent[k][1] != data:
            k += 1
        assert k < len(sent), "the reader produced a record the emulator never sent"
        k += 1
    before = [d for t, d in sent if t - emu.model._t0 < fault_s - 0.05]
    assert before and set(before) <= set(got), "records sent before the fault were lost"


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_five_cable_pulls_reopen_the_port_without_a_reset(transport):
    faults = parse_faults("cable@0.9:0.3,cable@1.6:0.5,cable@2.5:0.2,cable@3.1:0.6,cable@4.2:0.4")
    back = 4.6
    with running_emulator(small_track(STATIONS), transport=transport, faults=faults,
                          busy_s=LONG_SELF_TEST_S) as emu:
        reader = FastrakReader(emu.path, items=ITEMS, binary=True, reset_wait_s=LONG_SELF_TEST_S, **FAST)
        try:
            records = record_until(reader, emu, back)
            stats = reader.stats
        finally:
            reader.close()
    assert first_after(records, emu, back) - back < 10.0, stats  # a ^Y would have silenced the device for 30 s
    assert emu.stats.reconnects == 5 and stats.reconnects >= 1
    assert_sent_and_kept(records, emu, True, 0.9)


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_a_silent_device_is_probed_and_configured_again_without_a_reset(transport):
    with running_emulator(small_track(STATIONS), transport=transport, faults=parse_faults("busy@0.9:1.5"),
                          busy_s=LONG_SELF_TEST_S) as emu:
        reader = FastrakReader(emu.path, items=ITEMS, binary=False, reset_wait_s=LONG_SELF_TEST_S, **FAST)
        try:
            records = record_until(reader, emu, 2.4)
            stats = reader.stats
        finally:
            reader.close()
    assert first_after(records, emu, 2.4) - 2.4 < 10.0, stats
    assert stats.reconnects >= 1 and "probing" in stats.last_error
    assert_sent_and_kept(records, emu, False, 0.9)


@pytest.mark.parametrize("config, match", [
    (dict(items=(2, 2, 1)), "same quantity twice"),
    (dict(items=(2, 99, 1)), "unsupported"),
    (dict(items=()), "at least one item"),
    (dict(stations=(1, 5)), "among 1..4"),
    (dict(units="mm"), "units"),
    (dict(hemisphere=(1, 0)), "hemisphere"),
])
def test_host_side_configuration_errors_are_reported_at_once(config, match):
    with running_emulator(small_track((1,)), transport="url") as emu:
        with pytest.raises(ConfigError, match=match):
            FastrakReader(emu.path, **config, **FAST)
        # nothing was sent (no ^Y, no reset wait): on the in-process port a write reaches the device before it
        # returns, so the count is exact the moment the constructor has raised (a pty would need a wait)
        assert emu.stats.commands == 0


def test_record_with_a_bad_output_list_fails_at_once(tmp_path, capsys):
    out = tmp_path / "B-rot-1.take"
    with running_emulator(small_track((1,))) as emu:
        t0 = time.monotonic()
        code = cli_main(["record", "--port", emu.path, "--out", str(out), "--items", "2,2,1", "--seconds", "1"])
        took = time.monotonic() - t0
        assert emu.stats.commands == 0
    err = capsys.readouterr().err
    assert code == 2 and "same quantity twice" in err and "Traceback" not in err
    assert took < 5.0 and not out.exists()


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_a_port_that_vanishes_during_the_reset_wait_is_noticed_at_once(transport):
    with running_emulator(small_track((1,)), transport=transport, faults=parse_faults("cable@0.5:5")) as emu:
        client = FastrakClient(emu.path, command_gap_s=0.005)
        try:
            start = client.clock.monotonic()
            with pytest.raises(PortLost):
                client.reset(wait_s=LONG_SELF_TEST_S)
            waited = client.clock.monotonic() - start
        finally:
            client.close()
    assert waited < 5.0  # not the 30 s self-test wait
