"""The driver (client + reader), unmodified, against the emulator over a real pty: formats, modes, 1-4
stations, and recovery from every injected fault with the records before it kept."""

from __future__ import annotations

import os
import threading
import time

import numpy as np

import pytest

from armnet.fastrak.client import FastrakClient, FastrakError
from armnet.fastrak.codec import Record
from armnet.fastrak.faults import parse_faults
from armnet.fastrak.reader import FastrakReader
from armnet.fastrak.sensor_poses import records_to_poses
from armnet.poses import Poses, SensorTrack
from conftest_fastrak import nearest_sample_error, reencode, running_emulator, small_track

ITEMS = (2, 11, 1)
FAST = dict(command_gap_s=0.005, watchdog_s=0.5, reset_wait_s=0.35, retry_delay_s=0.05)


def run_reader(reader: FastrakReader, seconds: float, until=None) -> list[Record]:
    records = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        time.sleep(0.02)
        t0 = time.perf_counter()
        records += reader.drain_records()
        reader.latest_frame()
        _ = reader.stats
        assert time.perf_counter() - t0 < 0.05  # consumer calls never wait on the port
        if until is not None and until(records):
            break
    return records + reader.drain_records()


def sent_records(emu) -> list[tuple[float, int, bytes, bool]]:
    return list(emu.sent_log)


def assert_only_sent_records(records, emu, items, binary) -> None:
    """Every record the reader emitted is byte for byte one the emulator put on the line intact, in order."""
    sent = [data for _, _, data, intact in sent_records(emu) if intact]
    k = 0
    for rec in records:
        data = reencode(rec, items, binary)
        while k < len(sent) and sent[k] != data:
            k += 1
        assert k < len(sent), f"reader produced a record the emulator never sent: {rec}"
        k += 1


@pytest.mark.parametrize("stations", [1, 2, 3, 4])
@pytest.mark.parametrize("mode", ["continuous", "polled"])
@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_reader_streams_every_format_mode_and_station_count(stations, mode, binary):
    track = small_track(tuple(range(1, stations + 1)))
    with running_emulator(track) as emu:
        reader = FastrakReader(emu.path, mode=mode, poll_hz=20.0, items=ITEMS, units="cm", binary=binary,
                               hemisphere=(1, 0, 0), **FAST)
        try:
            records = run_reader(reader, 3.0, until=lambda r: len(r) >= 12 * stations)
            frame = reader.latest_frame()
            stats = reader.stats
        finally:
            reader.close()
    assert stats.connected and stats.last_error == "" and stats.stations == tuple(range(1, stations + 1))
    assert frame is not None and sorted(frame) == list(range(1, stations + 1))
    assert len(records) >= 12 * stations
    assert_only_sent_records(records, emu, ITEMS, binary)
    # values convert to the motion's poses (cm -> m, quaternion -> matrix)
    poses = records_to_poses(records, "cm")
    for s, p in poses.items():
        for i in range(0, len(p), max(1, len(p) // 5)):
            err_p, err_r = nearest_sample_error(track, s, p.pos[i], p.rot[i])
            assert err_p < (1e-6 if binary else 9e-5) and err_r < (1e-5 if binary else 5e-4)
    # cycles are complete and in station order
    order = [r.station for r in records]
    first = order.index(1)
    assert order[first:first + stations] == list(range(1, stations + 1))


def test_continuous_rate_is_120_hz_shared_by_the_stations():
    with running_emulator(small_track((1, 2))) as emu:
        reader = FastrakReader(emu.path, items=ITEMS, **FAST)
        try:
            run_reader(reader, 0.4)  # connect and settle
            reader.drain_records()
            records = run_reader(reader, 1.0)
        finally:
            reader.close()
    per_station = {s: [r for r in records if r.station == s] for s in (1, 2)}
    for recs in per_station.values():
        rate = (len(recs) - 1) / (recs[-1].arrival_s - recs[0].arrival_s)
        assert 50 < rate < 70  # 60 Hz nominal; the benchmark measures it precisely


def test_client_reports_errors_and_silence_clearly():
    with running_emulator(small_track((1,)), busy_s=1.0) as emu:
        with FastrakClient(emu.path, command_gap_s=0.005) as client:
            with pytest.raises(FastrakError, match="rejected"):
                client.send("O1,2,99")
                client.wait_readback("O", 0.5)
            client.reset(wait_s=0.0)
            with pytest.raises(FastrakError, match="no 'S' record"):
                client.status(timeout_s=0.3)  # the self-test is still running
            time.sleep(0.8)
            assert client.status().version == "1.1.7"
            with pytest.raises(ValueError):
                client.set_output_list(1, (2, 52))
            client.send("Q1,x", gap_s=0.0)  # rejected, but not what the next query waits on: noted, and it goes on
            assert client.output_list(1) == (2, 4, 1)
            assert any("Q1,x" in e and "-2" in e for e in client.errors)
            with pytest.raises(FastrakError, match="O7"):
                client.query("O7", "O")  # an error answering the query itself is raised


def test_reader_reports_a_missing_port_and_keeps_trying():
    reader = FastrakReader("/nonexistent/fastrak", **FAST)
    try:
        time.sleep(0.3)
        stats = reader.stats
        assert not stats.connected and "could not open port" in stats.last_error
        assert reader.latest_frame() is None and reader.drain_records() == []
    finally:
        reader.close()


# --- faults -------------------------------------------------------------------------------------------------------

FAULT_AT = 0.9


def run_with_fault(spec: str, *, stations=(1, 2), binary=True, link=None, recover_within=6.0):
    """Stream with one scheduled fault; return (records, stats, emulator, frames after the fault)."""
    with running_emulator(small_track(stations), faults=parse_faults(spec), link=link) as emu:
        reader = FastrakReader(emu.path, items=ITEMS, binary=binary, **FAST)
        try:
            records = run_reader(reader, FAULT_AT + 0.1)
            frames_at_fault = reader.stats.frames
            end = time.monotonic() + recover_within
            while time.monotonic() < end and reader.stats.frames < frames_at_fault + 10:
                records += run_reader(reader, 0.1)
            records += run_reader(reader, 0.3)
            stats = reader.stats
        finally:
            reader.close()
    return records, stats, emu, stats.frames - frames_at_fault


def assert_kept_before_fault(records, emu, items, binary, fault_time) -> None:
    t0 = emu._t0
    got = {reencode(r, items, binary) for r in records}
    before = [data for t, _, data, intact in sent_records(emu) if intact and t - t0 < fault_time - 0.05]
    assert before and all(d in got for d in before), "records sent before the fault were lost"


@pytest.mark.parametrize("spec", ["garbage@0.9:300", "truncate@0.9", "busy@0.9:0.4", "dropout@0.9:2"])
def test_reader_recovers_from_stream_faults(spec):
    records, stats, emu, frames_after = run_with_fault(spec)
    assert frames_after >= 10, stats
    assert_only_sent_records(records, emu, ITEMS, True)
    assert_kept_before_fault(records, emu, ITEMS, True, FAULT_AT)
    if spec.startswith(("garbage", "truncate")):
        assert stats.damaged > 0 and stats.reconnects == 0
    if spec.startswith("dropout"):
        assert stats.stations == (1,) and stats.reconnects >= 1  # ^Y re-read the connected receivers
    if spec.startswith("busy"):
        assert stats.reconnects >= 1


@pytest.mark.parametrize("own_link", [False, True])
def test_reader_recovers_from_a_pulled_cable(tmp_path, own_link):
    link = str(tmp_path / "fastrak") if own_link else None
    records, stats, emu, frames_after = run_with_fault("cable@0.9:0.4", link=link)
    assert emu.path == link if own_link else emu.path.endswith("tty")
    assert frames_after >= 10 and stats.reconnects >= 1 and emu.stats.reconnects == 1
    assert "link lost" in stats.last_error or "connecting" in stats.last_error
    assert 0.2 < stats.last_error_age_s < 4.0  # the error is reported, and it is history now
    assert_only_sent_records(records, emu, ITEMS, True)
    assert_kept_before_fault(records, emu, ITEMS, True, FAULT_AT)


@pytest.mark.parametrize("letter", ["x", "y"])
def test_status_letters_pass_through_and_streaming_continues(letter):
    records, stats, emu, frames_after = run_with_fault(f"{letter}@0.9:0.3", binary=False,
                                                       recover_within=0.6)
    flagged = [r for r in records if r.status == letter]
    assert 10 <= len(flagged) and records[-1].status == " " and stats.reconnects == 0
    assert_only_sent_records(records, emu, ITEMS, False)


def test_unread_records_do_not_block_the_reader_thread():
    with running_emulator(small_track((1,))) as emu:
        reader = FastrakReader(emu.path, items=ITEMS, **FAST)
        try:
            time.sleep(1.0)  # nobody drains: the queue just grows
            assert reader.stats.records >= 60
            done = threading.Event()
            threading.Thread(target=lambda: (reader.drain_records(), done.set()), daemon=True).start()
            assert done.wait(0.5)
        finally:
            reader.close()
    assert not os.path.exists(emu.path) or emu._master < 0


def test_reader_switches_stations_and_keeps_the_devices_own_output_list():
    track = small_track((1, 2, 3, 4))
    with running_emulator(track) as emu:
        reader = FastrakReader(emu.path, items=None, stations=(1, 3), **FAST)
        try:
            records = run_reader(reader, 3.0, until=lambda r: len(r) >= 30)
            frame, setup = reader.latest_frame(), reader.setup
        finally:
            reader.close()
    assert setup.stations == [1, 3] and setup.items == {1: (2, 4, 1), 3: (2, 4, 1)}
    assert sorted(frame) == [1, 3] and {r.station for r in records} == {1, 3}
    assert all(set(r.values) == {2, 4} for r in records)  # the default list: position and Euler angles
    poses = records_to_poses(records, "inches")
    for s in (1, 3):
        assert nearest_sample_error(track, s, poses[s].pos[-1], poses[s].rot[-1])[0] < 3e-4


def test_reader_waits_out_the_power_up_self_test():
    with running_emulator(small_track((1,)), power_on_busy=True, busy_s=0.8) as emu:
        reader = FastrakReader(emu.path, items=ITEMS, **FAST)
        try:
            time.sleep(0.5)
            assert reader.latest_frame() is None and not reader.stats.connected
            records = run_reader(reader, 4.0, until=lambda r: len(r) >= 20)
            stats = reader.stats
        finally:
            reader.close()
    assert len(records) >= 20 and stats.connected and "no 'S' record" in stats.last_error


def test_reader_clears_an_increment_left_on_the_device():
    t = small_track((1, 2)).t
    still = SensorTrack(t, {s: Poses([[0.5, 0.0, 0.3]] * len(t), [np.eye(3)] * len(t)) for s in (1, 2)})
    with running_emulator(still) as emu:
        emu.cfg.stations[2].increment = 1.0  # saved on the device by someone else: a still receiver goes quiet
        reader = FastrakReader(emu.path, items=ITEMS, **FAST)
        try:
            records = run_reader(reader, 2.0, until=lambda r: len(r) >= 40)
            frames = reader.stats.frames
        finally:
            reader.close()
    assert sum(r.station == 2 for r in records) >= 20 and frames >= 20


@pytest.mark.parametrize("mode", ["polled", "continuous"])
def test_ascii_reader_rides_out_a_schedule_of_faults(mode):
    spec = "garbage@0.6:200,truncate@1.0,cable@1.4:0.3,busy@2.6:0.3,garbage@3.8:50"
    fault_times = [f.at_s for f in parse_faults(spec)]
    with running_emulator(small_track((1, 2, 3)), faults=parse_faults(spec)) as emu:
        reader = FastrakReader(emu.path, mode=mode, poll_hz=30.0, items=ITEMS, binary=False, **FAST)
        frame_times = []
        try:
            end = time.monotonic() + 5.5
            last = 0
            records = []
            while time.monotonic() < end:
                records += run_reader(reader, 0.05)
                n = reader.stats.frames
                if n > last:
                    frame_times.append(time.monotonic() - emu._t0)
                    last = n
            stats = reader.stats
        finally:
            reader.close()
    # after every fault, complete frames come again by themselves before the next one
    for at, nxt in zip(fault_times, fault_times[1:] + [5.5]):
        assert any(at + 0.05 < t < nxt for t in frame_times), (at, nxt, stats)
    assert frame_times[-1] > 5.0 and stats.reconnects >= 2
    assert_only_sent_records(records, emu, ITEMS, False)
    assert_kept_before_fault(records, emu, ITEMS, False, fault_times[0])


def test_data_around_a_readback_is_kept():
    with running_emulator(small_track((1, 2))) as emu:
        with FastrakClient(emu.path, command_gap_s=0.005) as client:
            client.configure(binary=True)
            client.start_continuous()
            time.sleep(0.2)
            client.send(b"S", gap_s=0.1)  # the status record arrives in the middle of streaming data
            status = client.wait_readback("S")
            records = client.read_records(0.1)
            client.stop_continuous()
    sent = [d for _, _, d, ok in emu.sent_log if ok]
    got = [reencode(r, ITEMS, True) for r in records]
    assert status.kind == "S" and len(got) >= 20
    start = sent.index(got[0])
    assert sent[start:start + len(got)] == got  # nothing lost before or after the readback
