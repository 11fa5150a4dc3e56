"""The driver (client + reader), unmodified, back to back with a FASTRAK on each transport (python-can's
back-to-back tests are the model): the in-process ``fastrak://`` URL (on a free-running device clock), a real pty,
and a real device when ``ARMNET_FASTRAK_PORT`` names one (skipped otherwise; tests that need the emulator's
ground truth or its faults skip there). Formats, modes, 1-4 stations, low baud rates, and recovery from every
injected fault with the records before it kept.

Counts and rates come from the device cycle (the emulator's ``sent_log`` holds each record's device time;
a URL port stamps records on the device clock), never from sleeping; waits are for conditions.
"""

from __future__ import annotations

import collections
import os
import threading

import numpy as np
import pytest

from armnet.fastrak.client import FastrakClient, FastrakError
from armnet.fastrak.codec import Record
from armnet.fastrak.faults import parse_faults
from armnet.fastrak.frames import complete_frames
from armnet.fastrak.reader import FastrakReader
from armnet.fastrak.sensor_poses import records_to_poses
from armnet.poses import Poses, SensorTrack
from conftest_fastrak import (
    TRANSPORTS, device_elapsed, nearest_sample_error, reencode, running_emulator, small_track, wait_for,
)

ITEMS = (2, 11, 1)
FAST = dict(command_gap_s=0.005, watchdog_s=0.5, reset_wait_s=0.35, retry_delay_s=0.05)
REAL_PORT = os.environ.get("ARMNET_FASTRAK_PORT", "")
CYCLE_S = 1 / 120


class Bench:
    """One FASTRAK on one transport. ``start(track, **emulator kwargs)`` -> the port to open; ``emu`` is the
    emulator (None for a real device, whose receivers are whatever is plugged in)."""

    def __init__(self, transport: str) -> None:
        self.transport = transport
        self.emu = None
        self._running = None

    @property
    def real(self) -> bool:
        return self.transport == "device"

    def needs_emulator(self) -> None:
        if self.real:
            pytest.skip("needs the emulator's ground truth or its faults")

    def start(self, track: SensorTrack | None = None, **kwargs) -> str:
        if self.real:
            return REAL_PORT
        self._running = running_emulator(track, transport=self.transport, **kwargs)
        self.emu = self._running.__enter__()
        return self.emu.path

    def stop(self) -> None:
        if self._running is not None:
            self._running.__exit__(None, None, None)
            self._running = None

    def reader(self, track=None, emulator: dict | None = None, **kwargs) -> FastrakReader:
        return FastrakReader(self.start(track, **(emulator or {})), **{**FAST, **kwargs})

    def sent(self) -> list[tuple[float, int, bytes, bool]]:
        return list(self.emu.sent_log) if self.emu is not None else []


@pytest.fixture(params=TRANSPORTS + ("device",))
def bench(request):
    if request.param == "device" and not REAL_PORT:
        pytest.skip("no real FASTRAK: set ARMNET_FASTRAK_PORT to its serial port")
    b = Bench(request.param)
    yield b
    b.stop()


def collect(reader: FastrakReader, until, what: str = "records") -> list[Record]:
    """Drain the reader until ``until(records)``, calling every consumer method on the way (none waits on
    the port; a hung one would end the test by its timeout)."""
    records: list[Record] = []

    def done() -> bool:
        records.extend(reader.drain_records())
        reader.latest_frame()
        _ = reader.stats
        return until(records)

    wait_for(done, what=what)
    return records + reader.drain_records()


def assert_only_sent_records(records, bench: Bench, items, binary) -> None:
    """Every record the reader emitted is byte for byte one the emulator put on the line intact, in order."""
    if bench.emu is None:
        return
    sent = [data for _, _, data, intact in bench.sent() if intact]
    k = 0
    for rec in records:
        data = reencode(rec, items, binary)
        while k < len(sent) and sent[k] != data:
            k += 1
        assert k < len(sent), f"reader produced a record the emulator never sent: {rec}"
        k += 1


def device_times(records, bench: Bench, items, binary) -> dict[int, np.ndarray]:
    """Each received record's device time (emulator: from its sent log; real device: the host stamp)."""
    out: dict[int, list[float]] = collections.defaultdict(list)
    if bench.emu is None:
        for r in records:
            out[r.station].append(r.arrival_s)
    else:
        sent = [(t, data) for t, _, data, ok in bench.sent() if ok]
        k = 0
        for r in records:  # matched in order: a still receiver sends the same bytes twice
            data = reencode(r, items, binary)
            while sent[k][1] != data:
                k += 1
            out[r.station].append(sent[k][0])
            k += 1
    return {s: np.array(v) for s, v in out.items()}


class TestBackToBack:
    @pytest.mark.parametrize("stations", [1, 2, 3, 4])
    @pytest.mark.parametrize("mode", ["continuous", "polled"])
    @pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
    def test_reader_streams_every_format_mode_and_station_count(self, bench, stations, mode, binary):
        track = small_track(tuple(range(1, stations + 1)))
        want = tuple(range(1, stations + 1))
        reader = bench.reader(track, mode=mode, poll_hz=20.0, items=ITEMS, units="cm", binary=binary,
                              hemisphere=(1, 0, 0), stations=want)
        try:
            records = collect(reader, lambda r: len(r) >= 12 * stations)
            frame = reader.latest_frame()
            stats = reader.stats
        finally:
            reader.close()
        assert stats.connected and stats.last_error == "" and stats.stations == want
        assert frame is not None and sorted(frame) == list(want)
        assert_only_sent_records(records, bench, ITEMS, binary)
        order = [r.station for r in records]
        first = order.index(1)
        assert order[first:first + stations] == list(want)  # cycles are complete and in station order
        if bench.real:
            return
        # values convert to the motion's poses (cm -> m, quaternion -> matrix)
        for s, p in records_to_poses(records, "cm").items():
            for i in range(0, len(p), max(1, len(p) // 5)):
                err_p, err_r = nearest_sample_error(track, s, p.pos[i], p.rot[i])
                assert err_p < (1e-6 if binary else 9e-5) and err_r < (1e-5 if binary else 5e-4)

    @pytest.mark.parametrize("stations", [1, 2, 4])
    def test_continuous_rate_is_120_hz_shared_by_the_stations(self, bench, stations):
        want = tuple(range(1, stations + 1))
        reader = bench.reader(small_track(want), items=ITEMS, binary=True, stations=want)
        try:
            records = collect(reader, lambda r: len(r) >= 61 * stations)
        finally:
            reader.close()
        for s, t in device_times(records, bench, ITEMS, True).items():
            gaps = np.diff(t)
            if bench.real:  # the host's clock: a real line and a real OS
                rate = (len(t) - 1) / (t[-1] - t[0])
                assert 0.9 * 120 / stations < rate < 1.1 * 120 / stations, (s, rate)
            else:  # every record of a station comes exactly N cycles after its previous one
                assert np.allclose(gaps, stations * CYCLE_S, atol=1e-9), (s, np.unique(np.round(gaps / CYCLE_S)))

    @pytest.mark.parametrize("baud", [19200, 9600])
    def test_every_station_keeps_coming_at_a_low_baud_rate(self, bench, baud):
        """The fair order (device_model.FastrakDevice._cycle): four stations on a line too slow for them all
        each come at the same reduced rate, within one record."""
        bench.needs_emulator()
        reader = bench.reader(small_track(), emulator=dict(baud=baud), items=ITEMS, binary=True, watchdog_s=2.0)
        try:
            records = collect(reader, lambda r: len(r) >= 80)
        finally:
            reader.close()
        per_station = collections.Counter(r.station for r in records)
        assert set(per_station) == {1, 2, 3, 4}
        assert max(per_station.values()) - min(per_station.values()) <= 1, per_station
        t = device_times(records, bench, ITEMS, True)
        rates = [(len(v) - 1) / (v[-1] - v[0]) for v in t.values()]
        assert max(rates) < 120 / 4 and max(rates) - min(rates) < 0.05 * max(rates), rates
        assert bench.emu.stats.skipped_for_baud > 0

    def test_client_reports_errors_and_silence_clearly(self, bench):
        bench.needs_emulator()
        with FastrakClient(bench.start(small_track((1,)), busy_s=1.0), command_gap_s=0.005) as client:
            with pytest.raises(FastrakError, match="rejected"):
                client.send("O1,2,99")
                client.wait_readback("O", 0.5)
            client.reset(wait_s=0.0)
            with pytest.raises(FastrakError, match="no 'S' record"):
                client.status(timeout_s=0.3)  # the self-test is still running
            client.clock.sleep(0.8)  # the rest of the device's 1 s self-test
            assert client.status().version == "1.1.7"
            with pytest.raises(ValueError):
                client.set_output_list(1, (2, 52))
            client.send("Q1,x", gap_s=0.0)  # rejected, but not what the next query waits on: noted, and it goes on
            assert client.output_list(1) == (2, 4, 1)
            assert any("Q1,x" in e and "-2" in e for e in client.errors)
            with pytest.raises(FastrakError, match="O7"):
                client.query("O7", "O")  # an error answering the query itself is raised

    def test_unread_records_do_not_block_the_reader_thread(self, bench):
        reader = bench.reader(small_track((1,)), items=ITEMS)
        try:
            wait_for(lambda: reader.stats.records >= 60, what="60 records nobody drains")
            done = threading.Event()
            threading.Thread(target=lambda: (reader.drain_records(), done.set()), daemon=True).start()
            assert done.wait(5.0)
        finally:
            reader.close()

    def test_reader_switches_stations_and_keeps_the_devices_own_output_list(self, bench):
        bench.needs_emulator()
        track = small_track((1, 2, 3, 4))
        reader = bench.reader(track, items=None, stations=(1, 3))
        try:
            records = collect(reader, lambda r: len(r) >= 30)
            frame, setup = reader.latest_frame(), reader.setup
        finally:
            reader.close()
        assert setup.stations == [1, 3] and setup.items == {1: (2, 4, 1), 3: (2, 4, 1)}
        assert sorted(frame) == [1, 3] and {r.station for r in records} == {1, 3}
        assert all(set(r.values) == {2, 4} for r in records)  # the default list: position and Euler angles
        poses = records_to_poses(records, "inches")
        for s in (1, 3):
            assert nearest_sample_error(track, s, poses[s].pos[-1], poses[s].rot[-1])[0] < 3e-4

    def test_reader_waits_out_the_power_up_self_test(self, bench):
        bench.needs_emulator()
        reader = bench.reader(small_track((1,)), emulator=dict(power_on_busy=True, busy_s=0.8), items=ITEMS)
        try:
            records = collect(reader, lambda r: len(r) >= 20)
            stats = reader.stats
        finally:
            reader.close()
        assert stats.connected and "no 'S' record" in stats.last_error
        assert min(device_elapsed(bench.emu, r.arrival_s) for r in records) > 0.8  # nothing before the self-test ended

    def test_reader_clears_an_increment_left_on_the_device(self, bench):
        bench.needs_emulator()
        t = small_track((1, 2)).t
        still = SensorTrack(t, {s: Poses([[0.5, 0.0, 0.3]] * len(t), [np.eye(3)] * len(t)) for s in (1, 2)})
        port = bench.start(still)
        bench.emu.cfg.stations[2].increment = 1.0  # saved on the device by someone else: a still receiver goes quiet
        reader = FastrakReader(port, items=ITEMS, **FAST)
        try:
            records = collect(reader, lambda r: sum(x.station == 2 for x in r) >= 20)
            frames = reader.stats.frames
        finally:
            reader.close()
        assert frames >= 20

    def test_data_around_a_readback_is_kept(self, bench):
        with FastrakClient(bench.start(small_track((1, 2))), command_gap_s=0.005) as client:
            client.configure(binary=True)
            client.start_continuous()
            client.clock.sleep(0.2)
            client.send(b"S", gap_s=0.1)  # the status record arrives in the middle of streaming data
            status = client.wait_readback("S")
            records = client.read_records(0.1)
            client.stop_continuous()
        assert status.kind == "S" and len(records) >= 20
        if bench.emu is not None:
            sent = [d for _, _, d, ok in bench.sent() if ok]
            got = [reencode(r, ITEMS, True) for r in records]
            start = sent.index(got[0])
            assert sent[start:start + len(got)] == got  # nothing lost before or after the readback

    # --- faults (emulator only) ---------------------------------------------------------------------------------

    FAULT_AT = 0.9

    def run_with_fault(self, bench, spec: str, *, stations=(1, 2), binary=True, link=None, frames_after=10):
        """Stream with one scheduled fault until ``frames_after`` complete frames came after it (device time)."""
        bench.needs_emulator()
        reader = bench.reader(small_track(stations), emulator=dict(faults=parse_faults(spec), link=link),
                              items=ITEMS, binary=binary)
        emu = bench.emu
        try:
            def recovered(records) -> bool:
                later = [r for r in records if device_elapsed(emu, r.arrival_s) > self.FAULT_AT + 0.05]
                return len(complete_frames(later, reader.stats.stations or stations)) >= frames_after
            records = collect(reader, recovered, what=f"{frames_after} frames after the fault {spec}")
            stats = reader.stats
        finally:
            reader.close()
        return records, stats, emu

    def assert_kept_before_fault(self, records, emu, items, binary, fault_time) -> None:
        got = {reencode(r, items, binary) for r in records}
        before = [data for t, _, data, intact in emu.sent_log if intact and t - emu.model._t0 < fault_time - 0.05]
        assert before and all(d in got for d in before), "records sent before the fault were lost"

    @pytest.mark.parametrize("spec", ["garbage@0.9:300", "truncate@0.9", "busy@0.9:0.4", "dropout@0.9:2"])
    def test_reader_recovers_from_stream_faults(self, bench, spec):
        records, stats, emu = self.run_with_fault(bench, spec)
        assert_only_sent_records(records, bench, ITEMS, True)
        self.assert_kept_before_fault(records, emu, ITEMS, True, self.FAULT_AT)
        if spec.startswith(("garbage", "truncate")):
            assert stats.damaged > 0 and stats.reconnects == 0
        if spec.startswith("dropout"):
            assert stats.stations == (1,) and stats.reconnects >= 1  # ^Y re-read the connected receivers
        if spec.startswith("busy"):
            assert stats.reconnects >= 1

    @pytest.mark.parametrize("own_link", [False, True])
    def test_reader_recovers_from_a_pulled_cable(self, bench, tmp_path, own_link):
        if own_link and bench.transport != "pty":
            pytest.skip("a link is the pty's")
        link = str(tmp_path / "fastrak") if own_link else None
        records, stats, emu = self.run_with_fault(bench, "cable@0.9:0.4", link=link)
        if bench.transport == "pty":
            assert emu.path == link if own_link else emu.path.endswith("tty")
        assert stats.reconnects >= 1 and emu.stats.reconnects == 1
        assert "link lost" in stats.last_error or "connecting" in stats.last_error
        assert stats.last_error_age_s > 0  # the error is reported, and it is history now
        assert_only_sent_records(records, bench, ITEMS, True)
        self.assert_kept_before_fault(records, emu, ITEMS, True, self.FAULT_AT)

    @pytest.mark.parametrize("letter", ["x", "y"])
    def test_status_letters_pass_through_and_streaming_continues(self, bench, letter):
        records, stats, emu = self.run_with_fault(bench, f"{letter}@0.9:0.3", binary=False, frames_after=60)
        flagged = [r for r in records if r.status == letter]
        assert 10 <= len(flagged) and records[-1].status == " " and stats.reconnects == 0
        assert_only_sent_records(records, bench, ITEMS, False)

    @pytest.mark.parametrize("mode", ["polled", "continuous"])
    def test_ascii_reader_rides_out_a_schedule_of_faults(self, bench, mode):
        bench.needs_emulator()
        spec = "garbage@0.6:200,truncate@1.0,cable@1.4:0.3,busy@2.6:0.3,garbage@3.8:50"
        fault_times = [f.at_s for f in parse_faults(spec)]
        stations = (1, 2, 3)
        reader = bench.reader(small_track(stations), emulator=dict(faults=parse_faults(spec)), mode=mode,
                              poll_hz=30.0, items=ITEMS, binary=False)
        emu = bench.emu
        try:
            records = collect(reader, lambda r: bool(r) and device_elapsed(emu, r[-1].arrival_s) > 5.5,
                              what="5.5 s of device time")
            stats = reader.stats
        finally:
            reader.close()
        frame_times = [device_elapsed(emu, max(r.arrival_s for r in f.values()))
                       for f in complete_frames(records, stations)]
        # after every fault, complete frames come again by themselves before the next one
        for at, nxt in zip(fault_times, fault_times[1:] + [5.5], strict=True):
            assert any(at + 0.05 < t < nxt for t in frame_times), (at, nxt, stats)
        assert frame_times[-1] > 5.0 and stats.reconnects >= 2
        assert_only_sent_records(records, bench, ITEMS, False)
        self.assert_kept_before_fault(records, emu, ITEMS, False, fault_times[0])


def test_reader_reports_a_missing_port_and_keeps_trying():
    reader = FastrakReader("/nonexistent/fastrak", **FAST)
    try:
        wait_for(lambda: "could not open port" in reader.stats.last_error, what="the open error")
        assert not reader.stats.connected
        assert reader.latest_frame() is None and reader.drain_records() == []
    finally:
        reader.close()


def test_an_unknown_fastrak_url_is_refused_clearly():
    with pytest.raises(Exception, match="no device is registered"):
        FastrakClient("fastrak://nobody")
    with pytest.raises(Exception, match="unknown parameter"):
        FastrakClient("fastrak://?stations=4&colour=red")
