"""Takes that cannot silently change (issue rows 5, 6, 12): checksums over header.json, end.json and every
events.jsonl line, strict header types with the field named, only a partial last row torn, an explicit recovery
call that reads the rows before and after damage, validated take names, errors that name the take."""

from __future__ import annotations

import json
import random
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from armnet import takes
from armnet.body import THESIS_USERS, Calibration
from armnet.cli import main as cli_main
from armnet.fastrak.codec import Record
from armnet.takes import TakeError, TakeLabels, TakeWriter, open_take

STATIONS = {1: "torso", 2: "head", 3: "right_hand", 4: "left_hand"}
ROW = takes.RECORD_DTYPE.itemsize
FH = takes.RECORDS_FILE_HEADER.size
EVENTS = [{"t": 0.5, "kind": "grasp", "object": "cup", "hand": "right"},
          {"t": 0.75, "kind": "release", "object": "cup", "hand": "right"},
          {"t": 1.0, "kind": "vanish", "object": "ball", "hand": "left"}]


def record(i: int) -> Record:
    return Record(i % 4 + 1, " ", {2: (0.01 * i, 1.0, -2.0), 4: (10.0, 20.0, 30.0), 11: (1.0, 0.0, 0.0, 0.0)},
                  arrival_s=1000.0 + i / 120)


def write_take(path, n: int = 40, close: bool = True) -> TakeWriter:
    w = TakeWriter(path, labels=TakeLabels.from_name(path.name, notes="fuzz"), stations=STATIONS, units="cm",
                   output_list=[2, 4, 11, 1], calibration=Calibration(THESIS_USERS["B"], STATIONS))
    w.append(record(i) for i in range(n // 2))
    for e in EVENTS:
        w.add_event(e)
    w.append(record(i) for i in range(n // 2, n))
    if close:
        w.close()
    else:
        w.flush()
    return w


def snapshot(path):
    take = open_take(path)
    return take.header, take.rows.tobytes(), take.events


# --- row 5: header.json ------------------------------------------------------------------------------------------

def test_header_and_events_carry_checksums(tmp_path):
    p = tmp_path / "B-rot-1.take"
    write_take(p)
    raw = json.loads((p / "header.json").read_text())
    assert raw["version"] == 3 and raw["checksum"].startswith("sha256:")
    assert all("_check" in json.loads(line) for line in (p / "events.jsonl").read_text().splitlines())
    header, _, events = snapshot(p)
    assert "checksum" not in header and events == EVENTS


def test_a_changed_calibration_value_is_refused(tmp_path):
    p = tmp_path / "B-rot-1.take"
    write_take(p)
    text = (p / "header.json").read_text()
    assert '"shoulder_half_width_m": 0.225' in text
    (p / "header.json").write_text(text.replace('"shoulder_half_width_m": 0.225', '"shoulder_half_width_m": 0.625'))
    with pytest.raises(TakeError, match=r"header\.json: field 'checksum' does not match"):
        open_take(p)


@pytest.mark.parametrize("key, value, field", [
    ("labels", {"user": "B", "task": "rot", "run": "1", "session": 1, "notes": ""}, "labels.run"),
    ("labels", {"user": 7, "task": "rot", "run": 1}, "labels.user"),
    ("device", {"units": 5, "angles": "deg", "output_list": {}}, "device.units"),
    ("device", {"units": "cm", "angles": "deg", "output_list": {"1": "2,4"}}, "device.output_list.1"),
    ("device", {"units": "cm", "angles": "rad", "output_list": {}}, "device.angles"),
    ("stations", {"1": 3}, "stations.1"),
    ("stations", {"x": "torso"}, "stations.x"),
    ("calibration", {"measurements": []}, "calibration"),
    ("calibration", [1, 2], "calibration"),
    ("records", {"row_bytes": 112, "file": "../x.bin"}, "records.file"),
    ("name", "C-rot-1", "name"),
    ("extra", [], "extra"),
])
def test_wrong_header_types_name_the_file_and_field(tmp_path, key, value, field):
    p = tmp_path / "B-rot-1.take"
    write_take(p)
    header = takes.read_header(p)
    (p / "header.json").write_text(json.dumps(takes.with_checksum({**header, key: value})))
    with pytest.raises(TakeError, match=r"header\.json: field '" + field.split(".")[0]):
        open_take(p)
    with pytest.raises(TakeError) as err:
        open_take(p)
    assert field.split(".")[-1] in str(err.value)


def test_emulate_from_a_damaged_take_exits_with_a_message(tmp_path, capsys):
    p = tmp_path / "B-rot-1.take"
    write_take(p)
    header = takes.read_header(p)
    (p / "header.json").write_text(json.dumps(takes.with_checksum({**header, "stations": {"1": 3}})))
    assert cli_main(["emulate", "--motion", str(p), "--seconds", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "header.json: field 'stations.1'" in err and "Traceback" not in err


# --- fuzz: header.json / events.jsonl / end.json mutations, 0 silent changes -----------------------------------

def mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    kind = rng.randrange(7)
    i = rng.randrange(len(b))
    if kind == 0:
        b[i] ^= 1 << rng.randrange(8)                      # one bit flipped
    elif kind == 1:
        b[i] = rng.randrange(256)                          # one byte replaced
    elif kind == 2:
        del b[i:i + rng.randrange(1, 8)]                   # bytes deleted
    elif kind == 3:
        b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 4)))  # bytes inserted
    elif kind == 4:
        j = min(len(b), i + rng.randrange(1, 40))
        b[i:i] = b[i:j]                                    # a run duplicated
    elif kind == 5:
        del b[i:]                                          # truncated
    else:
        lines = bytes(b).split(b"\n")                      # two lines swapped
        a, c = rng.randrange(len(lines)), rng.randrange(len(lines))
        lines[a], lines[c] = lines[c], lines[a]
        b = bytearray(b"\n".join(lines))
    return bytes(b)


@pytest.mark.parametrize("target, closed", [("header.json", True), ("events.jsonl", True), ("events.jsonl", False),
                                            ("end.json", True)])
def test_mutations_never_open_silently_changed(tmp_path, target, closed):
    p = tmp_path / "B-rot-1.take"
    write_take(p, close=closed)
    original = snapshot(p)
    pristine = (p / target).read_bytes()
    rng = random.Random(target + str(closed))
    outcomes = {"refused": 0, "same": 0, "torn": 0}
    silent = []
    for trial in range(300):
        mutated = mutate(pristine, rng)
        if mutated == pristine:
            continue
        (p / target).write_bytes(mutated)
        try:
            got = snapshot(p)
        except TakeError:
            outcomes["refused"] += 1
            continue
        if got == original:
            outcomes["same"] += 1  # e.g. white space changed: the content is what was written
        elif (target == "events.jsonl" and not closed and pristine.startswith(mutated) and got[:2] == original[:2]
              and got[2] == original[2][:len(got[2])]):
            outcomes["torn"] += 1  # an unclosed take cut short: exactly what a crash leaves; whole lines kept
        else:
            silent.append((trial, mutated))
    (p / target).write_bytes(pristine)
    assert not silent, f"{len(silent)} silent changes, e.g. {silent[0]}"
    assert outcomes["refused"] > 150, outcomes


# --- row 6: records.bin and events.jsonl damage ------------------------------------------------------------------

@pytest.mark.parametrize("damage", ["delete", "duplicate", "insert", "flip"])
def test_mid_file_damage_in_an_unclosed_take_is_an_error_and_recoverable(tmp_path, damage):
    p = tmp_path / "B-rot-1.take"
    w = write_take(p, 40, close=False)
    data = bytearray((p / "records.bin").read_bytes())
    at = FH + 17 * ROW + 30  # inside row 17
    if damage == "delete":
        del data[at:at + 5]
    elif damage == "duplicate":
        data[at:at] = data[at - 30:at - 30 + ROW]
    elif damage == "insert":
        data[at:at] = b"\x00junk\x01"
    else:
        data[at] ^= 0x04
    (p / "records.bin").write_bytes(bytes(data))
    with pytest.raises(TakeError, match=r"records\.bin: .*row 17[ ,(]+byte 1920"):
        open_take(p)
    with pytest.warns(UserWarning, match="recovered"):
        take = open_take(p, on_corrupt="skip")
    expect = [i for i in range(40) if damage == "duplicate" or i != 17]  # a whole copied row is found again
    assert take.rows["seq"].tolist() == expect
    np.testing.assert_array_equal(take.rows["pos"][:, 0], 0.01 * np.array(expect))
    assert take.skipped_rows == sorted(set(range(40)) - set(expect))
    w.close()


def test_only_a_partial_last_row_is_torn(tmp_path):
    p = tmp_path / "B-rot-1.take"
    w = write_take(p, 40, close=False)
    full = (p / "records.bin").read_bytes()
    (p / "records.bin").write_bytes(full[:-50])
    take = open_take(p)
    assert len(take) == 39 and take.dropped_tail_bytes == ROW - 50
    (p / "records.bin").write_bytes(full[:-ROW] + full[-2 * ROW:-2 * ROW + 50])  # a partial row, but of row 38
    with pytest.raises(TakeError, match=r"the partial last row \(byte 4384, 50 bytes\) is not the start of row 39"):
        open_take(p)
    (p / "records.bin").write_bytes(full[:-ROW] + full[-ROW:][::-1])  # a whole last row garbled: not a crash
    with pytest.raises(TakeError, match=r"the last 1 rows \(from row 39.*not a torn write"):
        open_take(p)
    w.close()


def test_events_of_a_closed_take_cannot_lose_lines(tmp_path):
    p = tmp_path / "B-rot-1.take"
    write_take(p)
    lines = (p / "events.jsonl").read_text().splitlines(keepends=True)
    (p / "events.jsonl").write_text("".join(lines[:2]))  # cut at a line boundary
    with pytest.raises(TakeError, match=r"events\.jsonl: 2 events, but end\.json says 3"):
        open_take(p).events
    (p / "events.jsonl").write_text(lines[0] + lines[2])  # a middle line gone
    with pytest.raises(TakeError, match=r"events\.jsonl: line 2: field '_seq' is 2, expected 1"):
        open_take(p).events


@pytest.mark.parametrize("name", ["header.json", "records.bin", "end.json", "events.jsonl"])
def test_a_directory_in_place_of_a_take_file_is_named(tmp_path, name):
    p = tmp_path / "B-rot-1.take"
    write_take(p)
    (p / name).unlink()
    (p / name).mkdir()
    with pytest.raises(TakeError, match=rf"{name.replace('.', '[.]')}: (a directory|unreadable)"):
        open_take(p).events


# --- row 12: take names, disk full -------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", ["B\u202e-rot-1", "B\x07-rot-1", "B-ro\x00t-1", "../x-rot-1", "a/b-rot-1", "B-rot\n-1",
                                 ".-rot-1", "B-\u2028-1"])
def test_take_names_with_control_bidi_or_path_characters_are_refused(bad, tmp_path):
    with pytest.raises(TakeError, match="take (labels|name)"):
        TakeLabels.from_name(bad)
    with pytest.raises(TakeError):
        TakeWriter(tmp_path / "ok.take", labels={"user": bad.split("-")[0] or "x", "task": "rot\u202e", "run": 1},
                   stations=STATIONS)
    assert not (tmp_path / "ok.take").exists()


DISK_FULL = textwrap.dedent("""
    import resource, signal, sys
    from armnet.fastrak.codec import Record
    from armnet.takes import TakeLabels, TakeWriter
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)       # a full disk: writes fail with an error, no signal
    resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))
    w = TakeWriter(sys.argv[1], labels=TakeLabels.from_name("B-rot-1"), stations={1: "torso"})
    rec = Record(1, " ", {2: (1.0, 2.0, 3.0), 4: (0.0, 0.0, 0.0)}, 1.0)
    try:
        for _ in range(100):
            w.append([rec] * 100)
            w.flush()
    except OSError as exc:
        print("ERROR", exc)
""")


def test_a_full_disk_error_names_the_take(tmp_path):
    p = tmp_path / "B-rot-1.take"
    out = subprocess.run([sys.executable, "-c", DISK_FULL, str(p)], capture_output=True, text=True, timeout=60)
    assert out.stdout.startswith("ERROR") and str(p) in out.stdout, out
    assert "Traceback" not in out.stderr
