"""The device clock (armnet.device_clock): one byte stream read in chunks of 1 byte to 4 KB through the real codec
parser (deterministic transport: the device sends a record per 8.33 ms cycle at the line rate; the host's read
returns when its chunk is full or the line has been idle 20 ms, stamped when its last byte arrived plus a
deterministic read latency) gives the same sample indices and device times."""

from __future__ import annotations

import numpy as np
import pytest

from armnet.device_clock import CYCLE_S, LiveClock, device_times
from armnet.fastrak.codec import Layout, Record, StreamParser

ITEMS = (2, 4, 1)
BAUD = 115200


def _device_stream(seconds: float, stations=(1, 2, 3, 4), *, drift=5e-5, skip=(), lost_cycles=(), restart=None,
                   seed=0):
    """The device's side: (send start time on the host clock, bytes, true cycle index) per record sent.
    ``skip``: cycle indices whose record is not sent (one record lost); ``lost_cycles``: (first, count) runs of
    cycles with no output; ``restart``: (cycle, silence_s) the device goes quiet and starts a new cycle grid."""
    rng = np.random.default_rng(seed)
    layout = Layout(ITEMS, False)
    out = []
    n_cycles = int(seconds / CYCLE_S)
    lost = set()
    for first, count in lost_cycles:
        lost.update(range(first, first + count))
    shift = 0.0
    for c in range(n_cycles):
        if restart is not None and c == restart[0]:
            shift = restart[1] + 0.37 * CYCLE_S  # the new grid's phase is not the old one's
        if c in lost or c in skip:
            continue
        st = stations[c % len(stations)]
        if restart is not None and c >= restart[0]:
            st = stations[(c - restart[0]) % len(stations)]
        t = 10.0 + (c * CYCLE_S + shift) * (1.0 + drift)  # the device's oscillator runs slow against the host
        vals = {2: tuple(rng.uniform(-30, 30, 3)), 4: tuple(rng.uniform(-80, 80, 3))}
        out.append((t, layout.encode(st, " ", vals), c))
    return out


def _host_read(stream, chunk: int, idle_s: float = 0.02, seed: int = 1):
    """The host's side: records (arrival_s) as the codec parser stamps them for reads of ``chunk`` bytes."""
    rng = np.random.default_rng(seed)
    byte_s = 10.0 / BAUD
    # every byte's time on the line (a record's bytes go out back to back from its cycle's start)
    times, data = [], bytearray()
    line_free = 0.0
    for t, b, _ in stream:
        start = max(t, line_free)
        times.append(start + byte_s * np.arange(1, len(b) + 1))
        data += b
        line_free = start + byte_s * len(b)
    times = np.concatenate(times)
    parser = StreamParser(layouts={s: ITEMS for s in range(1, 5)}, readback_kinds={"E"})
    out: list[Record] = []
    i, n = 0, len(data)
    while i < n:
        j = i + 1
        # a read returns when full, or when the line is quiet for idle_s after the last byte
        while j < n and j - i < chunk and times[j] - times[j - 1] < idle_s:
            j += 1
        latency = 2e-4 + float(rng.uniform(0, 1e-3))
        out += [r for r in parser.feed(bytes(data[i:j]), float(times[j - 1] + latency)) if isinstance(r, Record)]
        i = j
    return out


CHUNKS = (1, 7, 64, 512, 4096)


@pytest.mark.parametrize("case", ["plain", "skips", "lost_rounds", "restart"])
def test_chunked_reads_give_the_same_device_times(case):
    kw = {"plain": {}, "skips": {"skip": {50, 51, 400, 1203}},
          "lost_rounds": {"lost_cycles": [(700, 8), (1500, 40)]}, "restart": {"restart": (1800, 2.5)}}[case]
    stream = _device_stream(30.0, **kw)
    truth = np.array([c for _, _, c in stream])
    got = {}
    for chunk in CHUNKS:
        recs = _host_read(stream, chunk)
        assert len(recs) == len(stream)
        dt = device_times([r.station for r in recs], [r.arrival_s for r in recs], [1, 2, 3, 4])
        got[chunk] = dt
        if case != "restart":
            np.testing.assert_array_equal(dt.index, truth, err_msg=f"chunk {chunk}")
        # relative to the host the device runs slow by the drift; how well the fitted map finds it depends on how
        # much timing the reads carry (a 4 KB read spans 0.7 s of records, its last one up to a cycle early)
        if case != "restart":  # (a restart starts a new grid: one line does not fit both)
            assert dt.host_rate == pytest.approx(1.0 + 5e-5, abs=2e-5 if chunk <= 64 else 4e-4)
    ref = got[1].device_s
    same = truth < 1800 if case == "restart" else slice(None)  # a new grid's phase is known to within a cycle
    for chunk, dt in got.items():
        np.testing.assert_allclose(dt.device_s[same], ref[same], atol=1e-4, err_msg=f"chunk {chunk}")
        np.testing.assert_allclose(dt.device_s, ref, atol=CYCLE_S + 1e-9, err_msg=f"chunk {chunk}")
    if case == "restart":  # the silence is counted in cycles from the envelope: the new grid to within a cycle
        err = got[1].index - truth
        assert np.all(err[truth < 1800] == 0)
        assert np.all(np.abs(err[truth >= 1800] - 300 - 0.37) <= 1.0)


def test_device_times_match_the_send_times_not_the_arrivals():
    stream = _device_stream(20.0)
    sent = np.array([t for t, _, _ in stream])
    for chunk, spread in ((64, 1e-3), (4096, 1.2e-2)):
        recs = _host_read(stream, chunk)
        arrival = np.array([r.arrival_s for r in recs])
        dt = device_times([r.station for r in recs], arrival)
        # on the host clock, device times are the send times plus the fixed time of one record on the line
        err = dt.host_s - sent
        assert np.ptp(err) < spread and 0 <= err.min() < 6e-3, chunk
        if chunk == 4096:
            assert len(np.unique(arrival)) < len(recs) / 20  # many records share a read
            assert np.max(arrival - sent) > 0.5  # arrival is late by most of a read


def test_live_clock_agrees_with_the_take_clock_on_a_plain_stream():
    stream = _device_stream(10.0, skip={33, 90})
    recs = _host_read(stream, 512)
    clock = LiveClock([1, 2, 3, 4])
    idx = []
    reads = np.flatnonzero(np.diff([r.arrival_s for r in recs])) + 1  # where one read's records end
    ends = list(reads[::3]) + [len(recs)]  # the solver thread drains whatever reads arrived since its last drain
    start = 0
    for end in ends:
        batch = recs[start:end]
        k, _ = clock.add([r.station for r in batch], [r.arrival_s for r in batch])
        idx.append(k)
        start = end
    idx = np.concatenate(idx)
    take = device_times([r.station for r in recs], [r.arrival_s for r in recs])
    np.testing.assert_array_equal(idx, take.index)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="not among the active stations"):
        device_times([1, 2, 5], [0.0, 0.1, 0.2], [1, 2])
    with pytest.raises(ValueError, match="NaN"):
        device_times([1, 2], [0.0, float("nan")])


def test_live_clock_ignores_a_station_that_is_not_active():
    clock = LiveClock([1, 2])
    k, t = clock.add([1, 2, 3, 1, 2], [0.0, 0.01, 0.01, 0.02, 0.03])
    assert k.tolist() == [0, 1, 1, 2, 3] and np.allclose(t, k * CYCLE_S)


def test_live_clock_per_frame_batches_equal_the_array_form_and_the_take_clock():
    # the solver thread's hand-off: one batch per complete frame (the reader wakes it once per frame), through
    # the plain-float path; the array form (add) of the same batches and the take's clock agree exactly
    stream = _device_stream(6.0, skip={41, 200})
    recs = _host_read(stream, 64)
    floats, arrays = LiveClock([1, 2, 3, 4]), LiveClock([1, 2, 3, 4])
    ends = [i + 1 for i, r in enumerate(recs) if r.station == 4] + [len(recs)]
    k_f, t_f, k_a, t_a = [], [], [], []
    start = 0
    for end in ends:
        batch = recs[start:end]
        k, t = floats.add_records(batch)
        assert isinstance(k, list) and all(isinstance(v, int) for v in k)
        k_f += k
        t_f += t
        k, t = arrays.add([r.station for r in batch], [r.arrival_s for r in batch])
        k_a += k.tolist()
        t_a += t.tolist()
        start = end
    take = device_times([r.station for r in recs], [r.arrival_s for r in recs])
    assert k_f == k_a == take.index.tolist()
    assert t_f == t_a == take.device_s.tolist()
