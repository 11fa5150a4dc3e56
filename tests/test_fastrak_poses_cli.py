"""Device values <-> sensor poses, the fault spec, and the ``emulate`` / ``record`` commands end to end."""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np
import pytest

from armnet.fastrak.client import FastrakClient
from armnet.fastrak.codec import Layout, Record
from armnet.fastrak.faults import Fault, parse_faults
from armnet.commands.motion_source import track_from_records
from armnet.fastrak.sensor_poses import (
    metres_per_unit, poses_to_values, records_to_poses, track_to_record_values, track_to_records,
)
from conftest_fastrak import nearest_sample_error, running_emulator, small_track


def test_units_convert_in_one_place():
    assert metres_per_unit("inches") == 0.0254 and metres_per_unit("cm") == 0.01
    with pytest.raises(ValueError):
        metres_per_unit("mm")


def test_every_rotation_form_gives_the_same_matrix():
    track = small_track((1,), duration_s=1.0)
    poses = track.stations[1]
    values = poses_to_values(poses, "cm")
    recs = [Record(1, " ", {c: tuple(values[c][i]) for c in (2, 4, 5, 6, 7, 11)}) for i in range(len(poses))]
    for codes in ((2, 11), (2, 5, 6, 7), (2, 4)):
        sub = [Record(r.station, r.status, {c: r.values[c] for c in codes}) for r in recs]
        got = records_to_poses(sub, "cm")[1]
        assert np.allclose(got.pos, poses.pos, atol=1e-12) and np.allclose(got.rot, poses.rot, atol=1e-9), codes


def test_manual_conventions_for_euler_and_direction_cosines():
    # azimuth 90 deg: the receiver's x (line of sight) points along the transmitter's +Y (right)
    rec = Record(1, " ", {2: (10.0, 0.0, 0.0), 4: (90.0, 0.0, 0.0)})
    p = records_to_poses([rec], "inches")[1]
    assert np.allclose(p.pos[0], [0.254, 0, 0]) and np.allclose(p.rot[0][:, 0], [0, 1, 0], atol=1e-12)
    # elevation 90 deg: x points up, which is -Z in the transmitter frame (+Z down)
    p = records_to_poses([Record(1, " ", {4: (0.0, 90.0, 0.0)})], "inches")[1]
    assert np.allclose(p.rot[0][:, 0], [0, 0, -1], atol=1e-12)
    # items 5/6/7 are rows of M: their first entries together are the receiver's x axis
    rows = {5: (0.0, -1.0, 0.0), 6: (1.0, 0.0, 0.0), 7: (0.0, 0.0, 1.0)}
    p = records_to_poses([Record(1, " ", rows)], "cm")[1]
    assert np.allclose(p.rot[0][:, 0], [0, 1, 0])
    # the device does not normalise the quaternion's sign: q and -q are the same rotation
    q = (0.5, 0.5, -0.5, 0.5)
    a = records_to_poses([Record(1, " ", {11: q})], "cm")[1].rot[0]
    b = records_to_poses([Record(1, " ", {11: tuple(-x for x in q)})], "cm")[1].rot[0]
    assert np.allclose(a, b)


def test_track_to_records_round_trips_through_the_codec():
    track = small_track((1, 2), duration_s=0.5, stylus=True)
    recs = track_to_records(track, "cm", codes=(2, 11))
    assert len(recs) == 2 * len(track) and [r.station for r in recs[:4]] == [1, 2, 1, 2]
    assert recs[0].values[16] == (0.0,) and 16 not in recs[1].values
    layout = Layout((2, 11, 16, 1), True)
    decoded = [layout.decode(layout.encode(r.station, r.status, r.values)) for r in recs]
    poses = records_to_poses(decoded, "cm")
    for s in (1, 2):
        assert np.allclose(poses[s].pos, track.stations[s].pos, atol=1e-6)
        assert np.allclose(poses[s].rot, track.stations[s].rot, atol=1e-5)
    values = track_to_record_values(track, "inches")
    assert np.allclose(values[1][2] * 0.0254, track.stations[1].pos)


def test_track_from_records_rebuilds_the_motion():
    track = small_track((1, 2), duration_s=1.5, stylus=True)
    back = track_from_records(track_to_records(track, "inches"), "inches")
    assert np.allclose(back.t, track.t) and np.allclose(back.stations[2].pos, track.stations[2].pos)
    assert np.array_equal(back.buttons[1], track.buttons[1])


def test_fault_spec():
    assert parse_faults("cable@4:0.5, garbage@1.5:64,truncate@2") == [
        Fault("garbage", 1.5, 64.0), Fault("truncate", 2.0), Fault("cable", 4.0, 0.5)]
    for bad in ("garbage", "melt@1", "x@soon", "y@-1"):
        with pytest.raises(ValueError):
            parse_faults(bad)


def test_emulate_command_prints_a_device_path_that_answers(tmp_path):
    link = str(tmp_path / "fastrak")
    proc = subprocess.Popen([sys.executable, "-m", "armnet", "emulate", "--stations", "2", "--seconds", "20",
                             "--busy-s", "0.2", "--link", link], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path == link  # the stable link (tests/test_cli.py checks the rest of `armnet emulate`)
        with FastrakClient(path, command_gap_s=0.01) as client:
            setup = client.configure(binary=True)
            assert setup.stations == [1, 2] and setup.status.version == "1.1.7"
            client.start_continuous()
            recs = client.read_records(0.5)
            assert len(recs) > 20 and {r.station for r in recs} == {1, 2}
    finally:
        proc.terminate()
        proc.wait(10)


def test_record_command_writes_a_take_from_the_emulator(tmp_path):
    from armnet.commands import record as record_cli
    from armnet.takes import open_take

    out = tmp_path / "B-rot-2.take"
    with running_emulator(small_track((1, 2, 3))) as emu:
        parser = argparse.ArgumentParser()
        record_cli.add_arguments(parser)
        args = parser.parse_args(["--port", emu.path, "--out", str(out), "--seconds", "1.0", "--items", "2,11,16,1"])
        assert record_cli.run(args) == 0
        inches = tmp_path / "B-rot-3.take"
        args = parser.parse_args(["--port", emu.path, "--out", str(inches), "--seconds", "0.5", "--units", "inches",
                                  "--format", "ascii", "--mode", "polled"])
        assert record_cli.run(args) == 0
    take = open_take(out)
    assert take.complete and take.name == "B-rot-2" and take.units == "cm"
    assert take.stations == {1: "torso", 2: "head", 3: "right_hand"}
    recs = take.to_records()
    assert len(recs) >= 80 and {r.station for r in recs} == {1, 2, 3}
    poses = records_to_poses(recs, take.units)
    for s in (1, 2, 3):
        assert nearest_sample_error(emu.track, s, poses[s].pos[-1], poses[s].rot[-1])[0] < 1e-5
    from armnet.commands.motion_source import load_motion
    replay = load_motion(str(inches))  # a take in inches ("in" in its header) plays back in metres
    assert len(replay) >= 10
    assert nearest_sample_error(emu.track, 2, replay.stations[2].pos[-1], replay.stations[2].rot[-1])[0] < 3e-4


def test_record_command_fails_clearly_without_a_device(tmp_path):
    from armnet.cli import main

    t0 = time.monotonic()
    code = main(["record", "--port", str(tmp_path / "nothing"), "--out", str(tmp_path / "B-rand-1.take"),
                 "--seconds", "1", "--connect-timeout-s", "1"])
    assert code == 2 and time.monotonic() - t0 < 5
    assert not (tmp_path / "B-rand-1.take").exists()


def test_motion_sources_take_bvh_and_task(tmp_path):
    from pathlib import Path

    from armnet.commands.motion_source import load_motion
    from armnet.takes import TakeWriter

    bvh = Path(__file__).parent / "fixtures" / "synthetic" / "daz_like.bvh"
    from_bvh = load_motion(str(bvh))
    assert sorted(from_bvh.stations) == [1, 2, 3, 4] and len(from_bvh) > 1
    assert np.all(from_bvh.stations[1].pos[:, 0] > 0)  # the subject stands in the transmitter's +X hemisphere

    track = small_track((1, 2), duration_s=1.0, stylus=True)
    take_dir = tmp_path / "B-rand-4.take"
    with TakeWriter(take_dir, labels={"user": "B", "task": "rand", "run": 4},
                    stations={1: "torso", 2: "head"}, units="cm", output_list=[2, 11, 16, 1]) as writer:
        writer.append(track_to_records(track, "cm", codes=(2, 11)))
    from_take = load_motion(str(take_dir))
    assert np.allclose(from_take.stations[2].pos, track.stations[2].pos, atol=1e-6)
    assert np.array_equal(from_take.buttons[1], track.buttons[1])

    task = load_motion("rot", duration_s=2.0)
    assert sorted(task.stations) == [1, 2, 3, 4] and task.t[-1] >= 1.9
    with pytest.raises(ValueError):
        load_motion(str(tmp_path / "nothing.csv"))


def test_emulator_plays_a_recorded_take_back():
    track = small_track((1,), duration_s=2.0)
    replay = track_from_records(track_to_records(track, "inches"), "inches")
    with running_emulator(replay) as emu:
        with FastrakClient(emu.path, command_gap_s=0.005) as client:
            client.configure(binary=True)
            client.poll()
            rec = client.read_records(0.2)[0]
    pose = records_to_poses([rec], "inches")[1]
    assert nearest_sample_error(track, 1, pose.pos[0], pose.rot[0])[0] < 1e-6
