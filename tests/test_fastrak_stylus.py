"""The reader's ``stylus_stations`` option: item 16 (the stylus switch) requested from chosen stations only,
against the emulator on both transports."""

from __future__ import annotations

import pytest

from armnet.fastrak.client import with_stylus
from armnet.fastrak.reader import FastrakReader
from conftest_fastrak import TRANSPORTS, running_emulator, small_track, wait_for

FAST = dict(command_gap_s=0.005, watchdog_s=0.5, reset_wait_s=0.35, retry_delay_s=0.05)


def test_with_stylus_keeps_cr_lf_last():
    assert with_stylus((2, 11, 1)) == (2, 11, 16, 1)
    assert with_stylus((2, 11)) == (2, 11, 16)
    assert with_stylus((2, 16, 1)) == (2, 16, 1)


@pytest.mark.parametrize("transport", TRANSPORTS)
def test_reader_requests_the_stylus_switch_from_station_1(transport):
    track = small_track((1, 2), duration_s=6.0, stylus=True)  # station 1's button is down every other second
    with running_emulator(track, transport=transport) as emu:
        reader = FastrakReader(emu.path, items=(2, 11, 1), stylus_stations=(1,), **FAST)
        records: list = []

        def both_states_seen() -> bool:
            records.extend(reader.drain_records())
            return {r.values[16][0] for r in records if r.station == 1 and 16 in r.values} == {0.0, 1.0}

        try:
            wait_for(both_states_seen, what="both stylus states")
            setup = reader.setup
        finally:
            reader.close()
    assert setup.items[1] == (2, 11, 16, 1) and setup.items[2] == (2, 11, 1)
    ones = [r for r in records if r.station == 1]
    twos = [r for r in records if r.station == 2]
    assert ones and twos
    assert all(16 in r.values for r in ones) and not any(16 in r.values for r in twos)
