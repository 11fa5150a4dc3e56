"""The reader's ``stylus_stations`` option: item 16 (the stylus switch) requested from chosen stations only,
against the emulator over a real pty."""

from __future__ import annotations

import time

from armnet.fastrak.client import with_stylus
from armnet.fastrak.reader import FastrakReader
from conftest_fastrak import running_emulator, small_track

FAST = dict(command_gap_s=0.005, watchdog_s=0.5, reset_wait_s=0.35, retry_delay_s=0.05)


def test_with_stylus_keeps_cr_lf_last():
    assert with_stylus((2, 11, 1)) == (2, 11, 16, 1)
    assert with_stylus((2, 11)) == (2, 11, 16)
    assert with_stylus((2, 16, 1)) == (2, 16, 1)


def test_reader_requests_the_stylus_switch_from_station_1():
    track = small_track((1, 2), duration_s=6.0, stylus=True)  # station 1's button is down every other second
    with running_emulator(track) as emu:
        reader = FastrakReader(emu.path, items=(2, 11, 1), stylus_stations=(1,), **FAST)
        records = []
        try:
            end = time.monotonic() + 8.0
            while time.monotonic() < end:
                time.sleep(0.02)
                records += reader.drain_records()
                states = {r.values[16][0] for r in records if r.station == 1 and 16 in r.values}
                if states == {0.0, 1.0}:
                    break
            setup = reader.setup
        finally:
            reader.close()
    assert setup.items[1] == (2, 11, 16, 1) and setup.items[2] == (2, 11, 1)
    ones = [r for r in records if r.station == 1]
    twos = [r for r in records if r.station == 2]
    assert ones and twos
    assert all(16 in r.values for r in ones) and not any(16 in r.values for r in twos)
    assert {r.values[16][0] for r in ones} == {0.0, 1.0}, "both switch states seen"
