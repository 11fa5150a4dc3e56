"""Takes: round trip, crash safety (a real recorder killed with SIGKILL), and clear errors for bad files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
from dataclasses import dataclass

import numpy as np
import pytest

from armnet import takes
from armnet.takes import TakeError, TakeLabels, TakeWriter, open_take

from armnet.fastrak.codec import Record

STATIONS = {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand"}


def make_record(i: int) -> Record:
    """Record number ``i`` of a deterministic stream (four stations in turn, list 2,4,11,1)."""
    st = i % 4 + 1
    q = np.array([1.0, 0.01 * (i % 7), -0.02 * (i % 5), 0.003 * i])
    q /= np.linalg.norm(q)
    return Record(station=st, status=" " if i % 11 else "x",
                  values={2: (0.01 * i, -2.5 + 0.001 * i, 30.25), 4: (i % 360 - 180.0, 12.5, -0.75),
                          11: tuple(q)}, arrival_s=1000.0 + i / 480.0)


def write_take(path, n: int, **kw) -> None:
    with TakeWriter(path, labels=TakeLabels.from_name("B-rot-3", session=1, notes="n"), stations=STATIONS,
                    output_list=[2, 4, 11, 1], source="test", **kw) as w:
        w.append(make_record(i) for i in range(n // 2))
        w.append([make_record(i) for i in range(n // 2, n)])


def test_round_trip_identical_samples(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 203)
    take = open_take(p)
    assert take.complete and len(take) == 203 and take.dropped_tail_rows == 0
    assert take.name == "B-rot-3" and take.labels == TakeLabels("B", "rot", 3, 1, "n")
    assert take.stations == STATIONS and take.units == "cm"
    for i in (0, 1, 57, 202):
        rec, row = make_record(i), take.rows[i]
        assert row["station"] == rec.station and chr(row["status"]) == rec.status
        assert row["arrival_s"] == rec.arrival_s and np.isnan(row["device_s"])
        np.testing.assert_array_equal(row["pos"], rec.values[2])
        np.testing.assert_array_equal(row["euler_deg"], rec.values[4])
        np.testing.assert_array_equal(row["quat"], rec.values[11])
        assert row["stylus"] == -1
        assert row["fields"] == takes.HAS_POS | takes.HAS_EULER | takes.HAS_QUAT
    assert np.array_equal(take.station_rows(3)["seq"], np.arange(2, 203, 4))


def test_records_come_back_as_records(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 9)
    back = open_take(p).to_records()
    for i, rec in enumerate(back):
        want = make_record(i)
        assert (rec.station, rec.status, rec.arrival_s) == (want.station, want.status, want.arrival_s)
        assert rec.values == {k: tuple(float(x) for x in v) for k, v in want.values.items()}


def test_readable_with_plain_numpy(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 20)
    header = json.loads((p / "header.json").read_text())
    dtype = takes.dtype_from_header(header)
    rows = np.fromfile(p / "records.bin", dtype=dtype, offset=header["records"]["offset"])
    assert dtype == takes.RECORD_DTYPE
    np.testing.assert_array_equal(rows["pos"][:, 0], 0.01 * np.arange(20))
    cols = open_take(p).columns()
    np.testing.assert_array_equal(cols["pos_x"], rows["pos"][:, 0])
    assert cols["quat_0"].shape == (20,)


def test_stylus_and_device_time(tmp_path):
    p = tmp_path / "A-rand-1.take"
    @dataclass
    class TimedRecord:  # a device that stamps its records (InterSense-style); the FASTRAK codec has no such field
        station: int
        status: str
        values: dict
        arrival_s: float
        device_s: float

    rec = TimedRecord(station=1, status=" ", values={2: (1.0, 2.0, 3.0), 16: (1.0,)}, arrival_s=5.0, device_s=4.25)
    with TakeWriter(p, labels={"user": "A", "task": "rand", "run": 1}, stations={1: "right_hand"},
                    output_list={1: [2, 16, 1]}) as w:
        w.append([rec])
    row = open_take(p).rows[0]
    assert row["stylus"] == 1 and row["device_s"] == 4.25 and np.isnan(row["quat"]).all()
    assert row["fields"] == takes.HAS_POS | takes.HAS_STYLUS | takes.HAS_DEVICE_TIME


def test_refuses_to_overwrite_and_bad_settings(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 4)
    with pytest.raises(FileExistsError):
        write_take(p, 4)
    assert len(open_take(p)) == 4  # recorded data untouched
    with pytest.raises(TakeError, match="item 5"):
        TakeWriter(tmp_path / "x.take", labels=TakeLabels("A", "rot", 1), stations=STATIONS, output_list=[2, 5])
    with pytest.raises(TakeError, match="units"):
        TakeWriter(tmp_path / "y.take", labels=TakeLabels("A", "rot", 1), stations=STATIONS, units="ft")
    with TakeWriter(tmp_path / "z.take", labels=TakeLabels("A", "rot", 1), stations=STATIONS) as w:
        with pytest.raises(TakeError, match="item 7"):
            w.append([Record(station=1, status=" ", values={7: (1.0, 0.0, 0.0)}, arrival_s=0.0)])


def test_take_names_parse():
    assert TakeLabels.from_name("H-highrot-1.take") == TakeLabels("H", "highrot", 1)
    assert TakeLabels.from_name("all-rand-12").run == 12
    for bad in ("B-rot", "B-rot-x", "rot-3", "-rot-3"):
        with pytest.raises(TakeError):
            TakeLabels.from_name(bad)


def test_units_spelled_like_the_driver(tmp_path):
    with TakeWriter(tmp_path / "A-rot-1.take", labels=TakeLabels("A", "rot", 1), stations=STATIONS,
                    units="inches") as w:
        w.append([make_record(0)])
    assert open_take(tmp_path / "A-rot-1.take").units == "in"


# ------------------------------------------------------------------------------------------- poses

from armnet.body import THESIS_USERS, Calibration, SensorOffset, body_in_torso_frame  # noqa: E402
from armnet.poses import Poses, SensorTrack  # noqa: E402
from armnet.rotations import matrix_from_euler_deg, matrix_from_quaternion  # noqa: E402


def random_track(n=50, stations=(1, 2, 3, 4), seed=0, buttons=False):
    rng = np.random.default_rng(seed)
    out = {}
    for s in stations:
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        out[s] = Poses(rng.uniform(-0.8, 0.8, (n, 3)), matrix_from_quaternion(q))
    b = {1: (np.arange(n) // 7) % 2} if buttons else {}
    return SensorTrack(np.arange(n) / 120.0 + 3.0, out, b)


def test_sensor_track_from_an_interleaved_stream(tmp_path):
    """Stations report in turn, each with its own arrival time; frames close on the last station."""
    p = tmp_path / "B-rot-3.take"
    write_take(p, 40)  # make_record: station i%4+1, arrival 1000 + i/480, list 2,4,11 in cm
    track = open_take(p).sensor_track()
    assert sorted(track.stations) == [1, 2, 3, 4] and len(track) == 10
    np.testing.assert_allclose(track.t, 1000.0 + (np.arange(10) * 4 + 3) / 480.0)
    for s in (1, 2, 3, 4):
        idx = np.arange(10) * 4 + s - 1
        recs = [make_record(i) for i in idx]
        np.testing.assert_allclose(track.stations[s].pos, 0.01 * np.array([r.values[2] for r in recs]))
        np.testing.assert_allclose(track.stations[s].rot, matrix_from_quaternion(np.array([r.values[11] for r in recs])),
                                   atol=1e-12)


def test_euler_only_take_uses_angles(tmp_path):
    p = tmp_path / "A-rot-1.take"
    rec = Record(station=1, status=" ", values={2: (1.0, 2.0, 3.0), 4: (30.0, -20.0, 10.0)}, arrival_s=0.5)
    with TakeWriter(p, labels=TakeLabels("A", "rot", 1), stations={1: "torso"}, units="in",
                    output_list=[2, 4, 1]) as w:
        w.append([rec])
    track = open_take(p).sensor_track()
    np.testing.assert_allclose(track.stations[1].pos[0], np.array([1.0, 2.0, 3.0]) * 0.0254)
    np.testing.assert_allclose(track.stations[1].rot[0], matrix_from_euler_deg(30.0, -20.0, 10.0), atol=1e-12)


def test_write_take_from_track_round_trip(tmp_path):
    track = random_track(60, buttons=True)
    cal = Calibration(THESIS_USERS["B"], stations=STATIONS,
                      offsets={"right_hand": SensorOffset(offset_m=np.array([0.0, -0.05, 0.02]))})
    p = takes.write_take_from_track(tmp_path / "B-rand-2.take", track, cal, TakeLabels("B", "rand", 2),
                                    source="test", extra={"seed": 0})
    take = open_take(p)
    assert take.complete and len(take) == 240 and take.header["extra"] == {"seed": 0}
    assert take.output_list(1) == [2, 4, 11, 16, 1] and take.output_list(2) == [2, 4, 11, 1]
    back = take.sensor_track()
    np.testing.assert_allclose(back.t, track.t)
    for s in track.stations:
        np.testing.assert_allclose(back.stations[s].pos, track.stations[s].pos, atol=1e-12)
        np.testing.assert_allclose(back.stations[s].rot, track.stations[s].rot, atol=1e-12)
    np.testing.assert_array_equal(back.buttons[1], track.buttons[1])
    assert take.calibration().to_dict() == cal.to_dict()
    t, parts = take.body_frames()
    want = body_in_torso_frame(track.stations, cal)
    np.testing.assert_allclose(t, track.t)
    for part in want:
        np.testing.assert_allclose(parts[part].pos, want[part].pos, atol=1e-12)
        np.testing.assert_allclose(parts[part].rot, want[part].rot, atol=1e-12)
    # the vectorised writer stores exactly the rows the recorder would for the same records
    from armnet.fastrak.sensor_poses import track_to_records
    recs = track_to_records(track, "cm", (2, 4, 11))
    assert take.rows.tobytes() == takes.records_to_rows(recs).tobytes()
    with pytest.raises(TakeError, match="differ from the calibration"):
        takes.write_take_from_track(tmp_path / "x.take", track, cal, TakeLabels("B", "rand", 2),
                                    stations={**STATIONS, 4: "right_upper_arm"})
    with pytest.raises(TakeError, match=r"station\(s\) \[2, 3, 4\] that the station map does not name"):
        takes.write_take_from_track(tmp_path / "y.take", track, None, TakeLabels("B", "rand", 2),
                                    stations={1: "torso"})
    assert not (tmp_path / "x.take").exists() and not (tmp_path / "y.take").exists()


def test_take_without_calibration_says_so(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 8)
    with pytest.raises(TakeError, match="header.json: the take has no calibration"):
        open_take(p).body_frames()


# ------------------------------------------------------------------------------------------- crash safety

RECORDER = textwrap.dedent("""
    import sys
    from dataclasses import dataclass, field
    from armnet.takes import TakeWriter, TakeLabels

    @dataclass
    class Rec:
        station: int
        status: str
        values: dict = field(default_factory=dict)
        arrival_s: float = 0.0

    w = TakeWriter(sys.argv[1], labels=TakeLabels("C", "rand", 2), stations={1: "torso", 2: "right_hand"},
                   output_list=[2, 11, 1], flush_interval_s=0.05)
    i, reported = 0, 0
    while True:
        w.append([Rec(i % 2 + 1, " ", {2: (i * 0.5, -i * 0.25, 7.0), 11: (1.0, 0.0, 0.0, 0.0)}, float(i))
                  for i in range(i, i + 3)])
        i += 3
        if w.rows_flushed != reported:
            reported = w.rows_flushed
            print(reported, flush=True)
""")


def test_kill_minus_9_keeps_everything_flushed(tmp_path):
    p = tmp_path / "C-rand-2.take"
    proc = subprocess.Popen([sys.executable, "-c", RECORDER, str(p)], stdout=subprocess.PIPE, text=True)
    reports: list[int] = []
    watchdog = threading.Timer(60.0, proc.kill)  # a recorder that never flushes ends the wait (and fails below)
    watchdog.start()
    try:
        while len(reports) < 3:  # killed mid-write after its third flush: rows after it are unflushed
            line = proc.stdout.readline()
            if not line:
                break
            reports.append(int(line))
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=5)
        watchdog.cancel()
    assert len(reports) == 3 and 0 < reports[0] < reports[1] < reports[2], reports
    flushed = reports[-1]
    take = open_take(p)
    assert not take.complete
    assert len(take) >= flushed
    seq = np.arange(len(take))
    np.testing.assert_array_equal(take.rows["seq"], seq)
    np.testing.assert_array_equal(take.rows["pos"][:, 0], seq * 0.5)
    np.testing.assert_array_equal(take.rows["station"], seq % 2 + 1)


def test_torn_last_row_is_dropped(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 10)
    (p / "end.json").unlink()  # as after a crash
    full = (p / "records.bin").read_bytes()
    for cut in (1, 50, 111):
        (p / "records.bin").write_bytes(full[:-cut])
        take = open_take(p)
        assert len(take) == 9 and take.dropped_tail_bytes == takes.RECORD_DTYPE.itemsize - cut
        np.testing.assert_array_equal(take.rows["pos"][:, 0], 0.01 * np.arange(9))
    # a whole last row garbled (zeros after a power cut) is dropped too
    (p / "records.bin").write_bytes(full[:-40] + bytes(40))
    assert len(open_take(p)) == 9 and open_take(p).dropped_tail_rows == 1


def test_a_long_garbled_tail_is_corruption_not_a_crash(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 10)
    (p / "end.json").unlink()
    with open(p / "records.bin", "ab") as f:
        f.write(bytes(takes.RECORD_DTYPE.itemsize * (takes.MAX_TORN_ROWS + 1)))
    with pytest.raises(TakeError, match=r"records\.bin: the last 2049 rows \(from row 10, byte 1136\) fail their checks"):
        open_take(p)
    with pytest.warns(UserWarning, match="recovered 10 intact row"):
        take = open_take(p, on_corrupt="skip")
    assert len(take) == 10 and take.dropped_tail_rows == takes.MAX_TORN_ROWS + 1


def test_torn_row_in_a_closed_take_is_an_error(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 10)
    data = (p / "records.bin").read_bytes()
    (p / "records.bin").write_bytes(data[:-5])
    with pytest.raises(TakeError, match="records.bin.*closed with 10 rows"):
        open_take(p)


def test_corrupt_middle_row_raises_or_is_skipped(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 10)
    data = bytearray((p / "records.bin").read_bytes())
    data[16 + 4 * 112 + 40] ^= 0x10  # flip one bit inside row 4's position
    (p / "records.bin").write_bytes(bytes(data))
    with pytest.raises(TakeError, match=r"records\.bin: corrupt row 4"):
        open_take(p)
    with pytest.warns(UserWarning, match="skipped 1 corrupt row"):
        take = open_take(p, on_corrupt="skip")
    assert take.skipped_rows == [4]
    np.testing.assert_array_equal(take.rows["seq"], [0, 1, 2, 3, 5, 6, 7, 8, 9])


def test_foreign_and_truncated_files_name_the_file(tmp_path):
    p = tmp_path / "B-rot-3.take"
    with pytest.raises(TakeError, match="not a take directory"):
        open_take(p)
    write_take(p, 3)
    header = (p / "header.json").read_text()
    (p / "header.json").write_text(header[: len(header) // 2])
    with pytest.raises(TakeError, match=r"header\.json: not valid JSON"):
        open_take(p)
    (p / "header.json").write_text(json.dumps({"schema": "something-else", "version": 1}))
    with pytest.raises(TakeError, match=r"header\.json: schema 'something-else'.*foreign"):
        open_take(p)
    newer = json.loads(header)
    newer["version"] = 99
    (p / "header.json").write_text(json.dumps(newer))
    with pytest.raises(TakeError, match="schema version 99 is newer"):
        open_take(p)
    (p / "header.json").write_text(header)
    (p / "header.json").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(TakeError, match="not UTF-8"):
        open_take(p)
    (p / "header.json").write_text(header)
    (p / "records.bin").write_bytes(b"PK\x03\x04" + bytes(200))
    with pytest.raises(TakeError, match=r"records\.bin: starts with .*not an armnet records file"):
        open_take(p)
    (p / "records.bin").write_bytes(b"")
    with pytest.raises(TakeError, match=r"records\.bin: truncated file header"):
        open_take(p)
    os.remove(p / "end.json")
    assert len(open_take(p)) == 0  # a take killed before its first flush is empty, not an error


# ------------------------------------------------------------------------------------------- collections

from armnet.take_sets import TakeCollection, parse_set_name  # noqa: E402


@pytest.fixture(scope="module")
def collection(tmp_path_factory):
    root = tmp_path_factory.mktemp("takes")
    for user in "ABC":
        for task in ("rand", "rot"):
            for run in (1, 2, 3):
                with TakeWriter(root / f"session1/{user}-{task}-{run}.take",
                                labels=TakeLabels(user, task, run, session=1), stations=STATIONS) as w:
                    w.append([make_record(i) for i in range(4)])
    with TakeWriter(root / "session2/H-highrot-1.take", labels=TakeLabels("H", "highrot", 1, session=2),
                    stations=STATIONS) as w:
        w.append([make_record(0)])
    (root / "notes.txt").write_text("not a take")
    return TakeCollection(root)


def test_parse_set_names():
    s = parse_set_name("A-both-1,2,3")
    assert (s.users, s.tasks, s.runs) == (("A",), ("rand", "rot"), (1, 2, 3))
    assert parse_set_name("A-rand-1-2-3").runs == (1, 2, 3)
    assert parse_set_name("all-rot-1,2").users == "all"
    assert parse_set_name("?-highrot-4").users == "?"
    assert parse_set_name("A,B-rot").runs is None
    assert parse_set_name("?-both-1,2").for_user("B").name == "B-both-1,2"
    for bad in ("rot", "A-dance-1", "A-rot-x", "-rot-1", "A-rot-1,y"):
        with pytest.raises(ValueError, match="set name"):
            parse_set_name(bad)


def test_select_like_the_thesis(collection):
    assert len(collection) == 19 and collection.users == ["A", "B", "C", "H"]
    assert collection.select("A-rot-1,2").names == ["A-rot-1", "A-rot-2"]
    assert collection.select("D-rand-2" if False else "C-rand-2").names == ["C-rand-2"]
    both = collection.select("A-both-1,2,3")
    assert both.names == [f"A-{t}-{r}" for t in ("rand", "rot") for r in (1, 2, 3)]
    assert both.cut_fraction == 0.5
    allrand = collection.select("all-rand-1,2")
    assert allrand.names == [f"{u}-rand-{r}" for u in "ABC" for r in (1, 2)]
    assert allrand.cut_fraction == pytest.approx(1 / 3)
    assert collection.select("all-highrot", session=2).names == ["H-highrot-1"]
    each = collection.select_each("?-rot-3")
    assert sorted(each) == ["A", "B", "C"] and each["B"].names == ["B-rot-3"]
    assert [t.name for t in collection.select("B-rot-3").open()] == ["B-rot-3"]


def test_select_errors(collection):
    with pytest.raises(TakeError, match="no takes in set 'A-rot-7'"):
        collection.select("A-rot-7")
    with pytest.raises(TakeError, match="no takes for user"):
        collection.select("A,Z-rot-1")
    with pytest.raises(ValueError, match="select_each"):
        collection.select("?-rot-1")


def test_cut_to_single_user_size(collection):
    sel = collection.select("all-rand-1,2")
    counts = {name: 300 + 30 * i for i, name in enumerate(sel.names)}
    cut = sel.cut_indices(counts, seed=4)
    single = sum(counts[n] for n in sel.names if n.startswith("C-"))
    total = sum(len(v) for v in cut.values())
    assert abs(total - sum(counts.values()) / 3) <= len(sel)  # one user's worth on average
    assert abs(total - single) < 0.25 * single
    for name, idx in cut.items():
        assert len(np.unique(idx)) == len(idx) and idx.max() < counts[name]
    assert all(np.array_equal(cut[n], sel.cut_indices(counts, seed=4)[n]) for n in cut)


def test_collection_names_a_bad_take(tmp_path):
    write_take(tmp_path / "B-rot-3.take", 2)
    (tmp_path / "X-rot-1.take").mkdir()
    (tmp_path / "X-rot-1.take" / "header.json").write_text("{}")
    with pytest.raises(TakeError, match=r"X-rot-1\.take/header\.json: schema None"):
        TakeCollection(tmp_path)


def test_labels_are_checked():
    for bad in ({"user": "", "task": "rot", "run": 1}, {"user": "A", "task": "r-ot", "run": 1},
                {"user": "A B", "task": "rot", "run": 1}, {"user": "A", "task": "rot", "run": -1},
                {"user": "A", "task": "rot"}, {"user": "A", "task": "rot", "run": "x"}):
        with pytest.raises(TakeError, match="take labels"):
            TakeLabels.from_dict(bad)


def test_bad_header_fields_name_the_file(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 2)
    header = json.loads((p / "header.json").read_text())
    for key, value, msg in (("labels", {"user": "B"}, "take labels"), ("device", [], "'device' is not an object"),
                            ("records", {"row_bytes": 64}, "rows of 64 bytes")):
        (p / "header.json").write_text(json.dumps(takes.with_checksum({**header, key: value})))
        with pytest.raises(TakeError, match=rf"header\.json: .*{msg}"):
            open_take(p)


def test_unserialisable_header_leaves_nothing(tmp_path):
    with pytest.raises(TakeError, match="not JSON-able"):
        TakeWriter(tmp_path / "A-rot-1.take", labels=TakeLabels("A", "rot", 1), stations=STATIONS,
                   extra={"x": float("nan")})
    assert not (tmp_path / "A-rot-1.take").exists()


def test_timer_flushes_without_further_appends(tmp_path):
    p = tmp_path / "A-rot-1.take"
    w = TakeWriter(p, labels=TakeLabels("A", "rot", 1), stations=STATIONS, flush_interval_s=0.1)
    try:
        w.append([make_record(i) for i in range(5)])
        assert w.wait_flushed(timeout_s=2.0) and w.rows_flushed == 5
        take = open_take(p)  # another reader, while the writer is still open
        assert len(take) == 5 and not take.complete
    finally:
        w.close()
    assert open_take(p).complete


def test_appends_from_several_threads(tmp_path):

    p = tmp_path / "A-rand-1.take"
    with TakeWriter(p, labels=TakeLabels("A", "rand", 1), stations=STATIONS, flush_interval_s=0.05) as w:
        def work(k):
            for j in range(50):
                w.append([make_record(1000 * k + j)])
        threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
    take = open_take(p)
    assert len(take) == 200
    np.testing.assert_array_equal(take.rows["seq"], np.arange(200))
    got = sorted(np.round(take.rows["pos"][:, 0] * 100).astype(int).tolist())
    assert got == sorted(1000 * k + j for k in range(4) for j in range(50))


def test_unclosed_writer_is_flushed_at_exit(tmp_path):
    p = tmp_path / "A-rot-2.take"
    code = textwrap.dedent(f"""
        from armnet.fastrak.codec import Record
        from armnet.takes import TakeWriter, TakeLabels
        w = TakeWriter({str(p)!r}, labels=TakeLabels("A", "rot", 2), stations={{1: "torso"}}, flush_interval_s=1.0)
        w.append([Record(1, " ", {{2: (1.0, 2.0, 3.0)}}, 0.5)])
    """)
    subprocess.run([sys.executable, "-c", code], check=True, timeout=30)
    take = open_take(p)
    assert len(take) == 1 and not take.complete


def test_procedural_motion_through_a_take_comes_back_in_the_torso_frame(tmp_path):
    """motion -> virtual sensors -> take -> body_frames gives the motion's own hands and head, torso-relative."""
    from armnet.motion import task_motion
    from armnet.virtual_sensors import sensor_track

    m = task_motion("rot", THESIS_USERS["C"], seed=2, duration_s=3.0)
    cap = sensor_track(m, parts=("torso", "head", "right_hand", "left_hand"))
    p = takes.write_take_from_track(tmp_path / "C-rot-1.take", cap.track, cap.calibration, TakeLabels("C", "rot", 1))
    t, parts = open_take(p).body_frames()
    np.testing.assert_allclose(t, m.t)
    for name, poses in (("right_hand", m.hand["right"]), ("left_hand", m.hand["left"]), ("head", m.head)):
        want = poses.relative_to(m.torso)
        np.testing.assert_allclose(parts[name].pos, want.pos, atol=1e-9)
        np.testing.assert_allclose(parts[name].rot, want.rot, atol=1e-9)


from hypothesis import given, settings, strategies as st  # noqa: E402

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
record_st = st.builds(
    lambda station, status, pos, eul, quat, stylus, t, has: Record(
        station, status, {k: v for k, v in ((2, pos), (4, eul), (11, quat), (16, stylus)) if k in has}, t),
    st.integers(1, 8), st.sampled_from(" xABz"), st.tuples(finite, finite, finite), st.tuples(finite, finite, finite),
    st.tuples(finite, finite, finite, finite), st.sampled_from([(0.0,), (1.0,)]), finite,
    st.sets(st.sampled_from([2, 4, 11, 16])))


@settings(max_examples=25, deadline=None)
@given(st.lists(record_st, max_size=30))
def test_any_records_round_trip(tmp_path_factory, records):
    p = tmp_path_factory.mktemp("rt") / "A-rand-1.take"
    with TakeWriter(p, labels=TakeLabels("A", "rand", 1), stations={1: "torso"}, output_list=[2, 4, 11, 16, 1]) as w:
        w.append(records)
    back = open_take(p).to_records()
    assert [(r.station, r.status, r.arrival_s) for r in back] == [(r.station, r.status, r.arrival_s) for r in records]
    assert [r.values for r in back] == [{k: tuple(map(float, v)) for k, v in r.values.items()} for r in records]


# ---------------------------------------------------------------------------------------------------- task events


def test_task_events_round_trip_inside_the_take(tmp_path):
    p = tmp_path / "B-rot-3.take"
    events = [{"t": 1000.5, "kind": "grasp", "object": "ArmNet Cylinder 0", "hand": "right"},
              {"t": 1001.25, "kind": "touch", "object": "ArmNet Cylinder 0", "hand": "right"}]
    with TakeWriter(p, labels=TakeLabels.from_name("B-rot-3"), stations=STATIONS, output_list=[2, 4, 11, 1]) as w:
        w.append(make_record(i) for i in range(8))
        for e in events:
            w.add_event(e)
        w.append(make_record(i) for i in range(8, 16))
        with pytest.raises(TakeError, match="finite number 't'"):
            w.add_event({"t": float("nan"), "kind": "grasp"})
        with pytest.raises(TakeError, match="string 'kind'"):
            w.add_event({"t": 1.0})
    take = open_take(p)
    assert take.events == events and len(take) == 16
    with pytest.raises(TakeError, match="after close"):
        w.add_event(events[0])
    # a take recorded without events has none
    write_take(tmp_path / "C-rot-1.take", 8)
    assert open_take(tmp_path / "C-rot-1.take").events == []


def test_task_events_torn_tail_dropped_corrupt_line_named(tmp_path):
    p = tmp_path / "B-rot-3.take"
    write_take(p, 8)
    (p / "end.json").unlink()  # as after a crash: only an unclosed take can have a torn line
    event = {"t": 1.5, "kind": "vanish", "object": "s"}
    good = takes.writer._event_line(event, p, seq=0)
    (p / takes.EVENTS_FILE).write_text(good + '{"t": 2.0, "ki')  # killed mid-write
    assert open_take(p).events == [event]
    second = takes.writer._event_line(event, p, seq=1)
    (p / takes.EVENTS_FILE).write_text(good + '{"t": "soon", "kind": "x"}\n' + second)
    with pytest.raises(TakeError, match=r"events\.jsonl: line 2 is not a task event"):
        open_take(p).events
    (p / takes.EVENTS_FILE).write_bytes(b"\xff\xfe garbage\n")
    with pytest.raises(TakeError, match=r"events\.jsonl"):
        open_take(p).events


def test_events_are_flushed_with_the_rows(tmp_path):
    p = tmp_path / "B-rot-3.take"
    w = TakeWriter(p, labels=TakeLabels.from_name("B-rot-3"), stations=STATIONS, output_list=[2, 4, 11, 1],
                   flush_interval_s=0.1)
    try:
        w.append([make_record(0)])
        assert w.wait_flushed(timeout_s=2.0)
        w.add_event({"t": 1000.0, "kind": "vanish", "object": "s", "hand": "left"})  # no rows after it
        assert w.wait_flushed(timeout_s=2.0)  # the background flush, no close: what a killed recorder leaves
        assert open_take(p).events == [{"t": 1000.0, "kind": "vanish", "object": "s", "hand": "left"}]
    finally:
        w.close()
