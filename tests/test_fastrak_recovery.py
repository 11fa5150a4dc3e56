"""Fault classification and recovery of the reader against the emulator over a real pty: a vanished port is
reopened (never reset), a silent device is probed before any reset, a host-side configuration error is reported
at once. The emulator's self-test time is long here (30 s) so any ``^Y`` the reader sent would show as a long gap;
the bounds are generous (a busy machine), the exact seconds are in benchmarks/bench_recovery.py."""

from __future__ import annotations

import time

import pytest

from armnet.cli import main as cli_main
from armnet.fastrak.client import ConfigError
from armnet.fastrak.faults import parse_faults
from armnet.fastrak.reader import FastrakReader
from conftest_fastrak import running_emulator, small_track
from test_fastrak_driver import ITEMS, assert_kept_before_fault, assert_only_sent_records

FAST = dict(command_gap_s=0.005, watchdog_s=0.5, retry_delay_s=0.05)
LONG_SELF_TEST_S = 30.0


def frames_after(reader, emu, at_s: float, within_s: float, records: list) -> bool:
    """Drain into ``records`` until 10 complete frames came after emulator time ``at_s`` (or ``within_s``)."""
    while emu.elapsed_s < at_s:
        time.sleep(0.02)
        records += reader.drain_records()
    start = reader.stats.frames
    end = time.monotonic() + within_s
    while time.monotonic() < end:
        time.sleep(0.02)
        records += reader.drain_records()
        if reader.stats.frames >= start + 10:
            return True
    return False


def test_five_cable_pulls_reopen_the_port_without_a_reset():
    spec = "cable@0.9:0.3,cable@1.6:0.5,cable@2.5:0.2,cable@3.1:0.6,cable@4.2:0.4"
    with running_emulator(small_track((1, 2)), faults=parse_faults(spec), busy_s=LONG_SELF_TEST_S) as emu:
        reader = FastrakReader(emu.path, items=ITEMS, binary=True, reset_wait_s=LONG_SELF_TEST_S, **FAST)
        records: list = []
        try:
            recovered = frames_after(reader, emu, 4.6, 10.0, records)
            stats = reader.stats
        finally:
            reader.close()
            records += reader.drain_records()
    assert recovered, stats  # a ^Y would have silenced the device for 30 s
    assert emu.stats.reconnects == 5 and stats.reconnects >= 1
    assert_only_sent_records(records, emu, ITEMS, True)
    assert_kept_before_fault(records, emu, ITEMS, True, 0.9)


def test_a_silent_device_is_probed_and_configured_again_without_a_reset():
    with running_emulator(small_track((1, 2)), faults=parse_faults("busy@0.9:1.5"),
                          busy_s=LONG_SELF_TEST_S) as emu:
        reader = FastrakReader(emu.path, items=ITEMS, binary=False, reset_wait_s=LONG_SELF_TEST_S, **FAST)
        records: list = []
        try:
            recovered = frames_after(reader, emu, 2.4, 10.0, records)
            stats = reader.stats
        finally:
            reader.close()
            records += reader.drain_records()
    assert recovered, stats
    assert stats.reconnects >= 1 and "probing" in stats.last_error
    assert_only_sent_records(records, emu, ITEMS, False)
    assert_kept_before_fault(records, emu, ITEMS, False, 0.9)


@pytest.mark.parametrize("config, match", [
    (dict(items=(2, 2, 1)), "same quantity twice"),
    (dict(items=(2, 99, 1)), "unsupported"),
    (dict(items=()), "at least one item"),
    (dict(stations=(1, 5)), "among 1..4"),
    (dict(units="mm"), "units"),
    (dict(hemisphere=(1, 0)), "hemisphere"),
])
def test_host_side_configuration_errors_are_reported_at_once(config, match):
    with running_emulator(small_track((1,))) as emu:
        with pytest.raises(ConfigError, match=match):
            FastrakReader(emu.path, **config, **FAST)
        time.sleep(0.1)
        assert emu.stats.commands == 0  # nothing was sent: no ^Y, no reset wait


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
