"""The emulator against the manual's byte formats and against other hosts' init/sync/read paths, with plain
pyserial on the host side, over both transports (the in-process ``fastrak://`` URL on the device clock, and a
real pty): the same bytes on either."""

from __future__ import annotations

import functools
import struct

import numpy as np
import pytest

from armnet.fastrak.codec import Layout, StreamParser, parse_error, parse_status
from armnet.poses import Poses, SensorTrack
from armnet.rotations import matrix_from_euler_deg, matrix_from_quaternion
from conftest_fastrak import (
    TRANSPORTS, command, nearest_sample_error, open_port, port_clock, read_exactly, read_for, read_line,
    running_emulator, small_track,
)

ID32 = b" Polhemus Fastrak 3".ljust(32)


@pytest.fixture(params=TRANSPORTS)
def running(request):
    """``running(track, **emulator kwargs)``: the emulator on one transport, as a context manager."""
    return functools.partial(running_emulator, transport=request.param)


def test_status_and_readbacks_have_the_real_units_bytes(running):
    with running(connected=(1, 2)) as emu, open_port(emu.path) as port:
        command(port, b"u")
        port.write(b"S")
        assert read_exactly(port, 55) == b"21S3F2    F33  1.1.7 " + ID32 + b"\r\n"  # real unit, protocol notes 2.2
        expected = {
            b"O1\r": b"21O 2 4 1\r\n",
            b"l1\r": b"21l1100\r\n",
            b"H1\r": b"21H  1.000  0.000  0.000\r\n",
            b"v\r": b"2 v  0.200  0.200  0.800  0.950\r\n",
            b"x\r": b"2 x  0.200  0.200  0.800  0.950\r\n",
            b"y\r": b"2 y0\r\n",
            b"X\r": b"2 X" + ID32 + b"\r\n",
            b"G2\r": b"22G   0.00   0.00   0.00\r\n",
            b"I1\r": b"21I   0.00\r\n",
        }
        for cmd, reply in expected.items():
            port.write(cmd)
            assert read_line(port) == reply, cmd
        lengths = {b"A1\r": 68, b"Q1\r": 59, b"V1\r": 53, b"r1\r": 29}
        for cmd, n in lengths.items():
            port.write(cmd)
            line = read_line(port)
            assert len(line) == n and line[:3] == b"21" + cmd[:1], cmd


def test_settings_change_and_read_back(running):
    with running(connected=(1,)) as emu, open_port(emu.path) as port:
        for cmd in (b"O1,2,11,16,1\r", b"H1,0,0,1\r", b"l2,1\r", b"x0.2,0.2,0.8,0.8\r", b"y1\r", b"f", b"C"):
            command(port, cmd, 0.01)
        command(port, b"c", 0.05)
        port.reset_input_buffer()
        for cmd, reply in {b"O1\r": b"21O 21116 1\r\n", b"H1\r": b"21H  0.000  0.000  1.000\r\n",
                           b"l1\r": b"21l1100\r\n", b"x\r": b"2 x  0.200  0.200  0.800  0.800\r\n",
                           b"y\r": b"2 y1\r\n"}.items():
            port.write(cmd)
            assert read_line(port) == reply, cmd
        port.write(b"S")
        status = parse_status(StreamParser().feed(read_exactly(port, 55))[0])
        assert status.binary and not status.continuous and status.units == "inches"


def test_bad_commands_get_error_records_and_the_device_carries_on(running):
    with running(connected=(1,)) as emu, open_port(emu.path) as port:
        port.write(b"t")  # VRPN's InterSense toggle: not a FASTRAK command
        err = parse_error(StreamParser().feed(read_line(port))[0])
        assert err.code == -99 and err.command == "t"
        port.write(b"O1,2,99\r")
        err = parse_error(StreamParser().feed(read_line(port))[0])
        assert err.code == -3 and err.command == "O1,2,99"
        port.write(b"H1,a,0,0\r")
        assert parse_error(StreamParser().feed(read_line(port))[0]).code == -2
        port.write(b"O1\r")
        assert read_line(port) == b"21O 2 4 1\r\n"


def test_reinit_is_silent_while_busy_then_restores_the_saved_setup(running):
    with running(connected=(1,), busy_s=0.5) as emu, open_port(emu.path, timeout_s=0.05) as port:
        command(port, b"u")
        command(port, b"\x0b")  # ^K: save (cm)
        command(port, b"f")
        command(port, b"C")
        command(port, b"\x19", 0.05)  # ^Y
        port.reset_input_buffer()
        port.write(b"S")  # ignored during the self-test
        assert read_exactly(port, 55, timeout_s=0.3) == b""
        port_clock(port).sleep(0.3)
        port.write(b"S")
        status = parse_status(StreamParser().feed(read_exactly(port, 55))[0])
        assert status.units == "cm" and not status.binary and not status.continuous
        assert port.read(100) == b""  # continuous output did not come back by itself


def test_polled_default_records_are_47_bytes_in_station_order_and_match_the_motion(running):
    track = small_track((1, 2, 3))
    with running(track) as emu, open_port(emu.path) as port:
        port.write(b"P")
        data = read_exactly(port, 3 * 47)
        recs = [Layout((2, 4, 1), False).decode(data, 47 * k) for k in range(3)]
        assert [r.station for r in recs] == [1, 2, 3]
        for r in recs:
            pos = np.array(r.values[2]) * 0.0254
            err_p, err_r = nearest_sample_error(track, r.station, pos, matrix_from_euler_deg(*r.values[4]))
            assert err_p < 0.0003 and err_r < 0.001


def test_hemisphere_mirrors_positions_on_the_wrong_side(running):
    t = np.arange(0.0, 2.0, 1 / 120)
    behind = SensorTrack(t, {1: Poses(np.tile([-0.5, 0.2, 0.3], (len(t), 1)), np.tile(np.eye(3), (len(t), 1, 1)))})
    with running(behind) as emu, open_port(emu.path) as port:
        layout = Layout((2, 4, 1), False)
        port.write(b"P")
        assert layout.decode(read_exactly(port, 47)).values[2] == pytest.approx((19.69, -7.87, -11.81), abs=0.01)
        command(port, b"H1,-1,0,0\r")
        port.write(b"P")
        assert layout.decode(read_exactly(port, 47)).values[2] == pytest.approx((-19.69, 7.87, 11.81), abs=0.01)


def test_envelopes_set_status_letters(running):
    with running(small_track((1,))) as emu, open_port(emu.path) as port:
        layout = Layout((2, 4, 1), False)
        port.write(b"P")
        assert layout.decode(read_exactly(port, 47)).status == " "
        command(port, b"V1,5,5,5,-5,-5,-5\r")  # a 5-inch box: the receiver (> 12 in away) is outside
        port.write(b"P")
        assert layout.decode(read_exactly(port, 47)).status == "x"
        command(port, b"V1,100,100,100,-100,-100,-100\r")
        command(port, b"Q1,1,1,1,-1,-1,-1\r")
        port.write(b"P")
        assert layout.decode(read_exactly(port, 47)).status == "y"


def test_low_baud_rate_discards_whole_solutions(running):
    # 47-byte records at 9600 baud take 49 ms: only every 6th 8.33 ms cycle finds the line free (about 20 Hz)
    with running(small_track((1,)), baud=9600) as emu, open_port(emu.path, timeout_s=0.05) as port:
        command(port, b"C", 0.0)
        data = read_for(port, 1.5)
        port.write(b"c")
    recs = StreamParser().feed(data)
    assert 24 <= len(recs) <= 36 and emu.stats.skipped_for_baud > 100
    assert len(data) == 47 * len(recs)  # whole records only


# --- other hosts' paths (protocol notes 5.1-5.4), each reproduced byte for byte at the wire ----------------------

def _vrpn_reset_and_start(port, stations, stylus: bool) -> None:
    """vrpn_Tracker_Fastrak::reset() at its first escalation levels, minus the long sleeps."""
    command(port, b"\r")
    command(port, b"c", 0.1)
    port.reset_input_buffer()
    port.write(b"S")
    status = read_exactly(port, 55)
    assert len(status) in (54, 55) and status[:1] == b"2" and status[-1:] == b"\n"
    for i in stations:
        command(port, f"O{i},2,11{',16' if stylus else ''},0\r".encode())
    if stylus:
        command(port, b"e1,0\r")
    command(port, b"x0.2,0.2,0.8,0.8\r")
    command(port, b"v0.2,0.2,0.8,0.8\r")
    port.reset_input_buffer()
    command(port, b"f", 0.01)
    command(port, b"C", 0.0)


def _vrpn_get_reports(port, n_reports: int, stylus: bool) -> list[tuple[int, tuple, tuple, int | None]]:
    """vrpn_Tracker_Fastrak::get_report(): sync on '0', station byte, length 32 (+2 stylus), check byte 3 and
    the trailing space, decode little-endian floats; flush and resync on any failure."""
    length = 32 + (2 if stylus else 0)
    reports, failures = [], 0
    while len(reports) < n_reports and failures < 50:
        b = port.read(1)
        if b != b"0":
            failures += 1
            continue
        rest = read_exactly(port, length - 1)
        buf = b + rest
        if len(buf) != length or buf[1:2] not in b"1234" or not (buf[2:3] == b" " or buf[2:3].isalpha()) \
                or buf[-1:] != b" ":
            port.reset_input_buffer()
            failures += 1
            continue
        pos = struct.unpack("<3f", buf[3:15])
        quat = struct.unpack("<4f", buf[15:31])
        button = buf[32] - ord("0") if stylus else None
        reports.append((buf[1] - ord("0"), pos, quat, button))
    return reports


@pytest.mark.parametrize("stylus", [False, True])
def test_vrpn_fastrak_driver_path(running, stylus):
    track = small_track((1, 2), stylus=stylus)
    with running(track) as emu, open_port(emu.path, timeout_s=0.2) as port:
        _vrpn_reset_and_start(port, (1, 2), stylus)
        reports = _vrpn_get_reports(port, 40, stylus)
        command(port, b"c")
    assert len(reports) == 40
    assert {r[0] for r in reports} == {1, 2}
    for station, pos, quat, button in reports:
        err_p, err_r = nearest_sample_error(track, station, np.array(pos) * 0.0254, matrix_from_quaternion(quat))
        assert err_p < 1e-5 and err_r < 1e-4
        if stylus:
            assert button in (0, 1)


def test_vrui_polhemus_fastrak_path(running):
    """Vrui: S with a 2+station+S match, per-station l/R/b/H/O with CR LF, tip-offset readback in ASCII,
    then binary Euler records found by the previous record's CR LF."""
    track = small_track((1, 2), stylus=True)
    with running(track) as emu, open_port(emu.path, timeout_s=0.2) as port:
        command(port, b"c")
        port.reset_input_buffer()
        port.write(b"S")
        line = read_line(port)
        assert line[:1] == b"2" and line[1:2] in b"1234" and line[2:3] == b"S"
        for i in (1, 2):
            for cmd in (f"l{i},1", f"R{i}", f"b{i}", f"H{i},1.0,0.0,0.0", f"O{i},2,4,16,1"):
                command(port, f"{cmd}\r\n".encode(), 0.01)
        command(port, b"e1,0\r\n")
        command(port, b"F")
        port.reset_input_buffer()
        port.write(b"N1,\r\n")
        assert read_line(port)[:3] == b"21N"
        for c in (b"d", b"U", b"f", b"C"):
            command(port, c, 0.01)
        data = read_exactly(port, 31 * 40, timeout_s=1.5)
        command(port, b"c")
    # Vrui's sync: CR LF, '0', station, status; then 3+3 floats and (station 1) the 2 stylus bytes
    starts = [i + 2 for i in range(len(data) - 2) if data[i:i + 2] == b"\r\n" and data[i + 2:i + 3] == b"0"]
    checked = 0
    for s in starts:
        rec = data[s:s + 31]
        if len(rec) < 31:
            break
        station = rec[1] - ord("0")
        x = struct.unpack("<6f", rec[3:27])
        assert rec[27:28] == b" " and rec[28:29] in b"01" and rec[29:31] == b"\r\n"
        err_p, err_r = nearest_sample_error(track, station, np.array(x[:3]) * 0.0254, matrix_from_euler_deg(*x[3:]))
        assert err_p < 1e-5 and err_r < 1e-4
        checked += 1
    assert checked >= 30


def test_vr_juggler_polled_binary_path(running):
    track = small_track((1, 2))
    with running(track) as emu, open_port(emu.path) as port:
        for c in (b"c", b"f"):
            command(port, c)
        port.reset_input_buffer()
        port.write(b"S")
        s = read_exactly(port, 55)
        assert s[0:1] == b"2" and s[2:3] == b"S" and s[15:20] == b"1.1.7"
        command(port, b"O1,2,11,1\r")
        command(port, b"O2,2,11,1\r")
        port.write(b"l1\r")
        states = read_exactly(port, 9)[3:7]
        assert states == b"1100"
        for _ in range(5):
            port.write(b"P")
            data = read_exactly(port, 2 * 33)
            for k, station in enumerate((1, 2)):
                rec = data[33 * k:33 * (k + 1)]
                assert rec[:3] == f"0{station} ".encode() and rec[-2:] == b"\r\n"
                pos, quat = struct.unpack("<3f", rec[3:15]), struct.unpack("<4f", rec[15:31])
                err_p, _ = nearest_sample_error(track, station, np.array(pos) * 0.0254, matrix_from_quaternion(quat))
                assert err_p < 1e-5


def test_georgia_tech_daemon_path_with_lf_terminators(running):
    track = small_track((1,))
    with running(track) as emu, open_port(emu.path) as port:
        command(port, b"P\n")
        port.reset_input_buffer()
        for c in (b"O1,52,61,50\n", b"u\n", b"f\n", b"C\n"):
            command(port, c, 0.01)
        port.reset_input_buffer()
        got = 0
        while got < 20:  # skip to '0', check station and ' ', 7 floats, trailing ' '
            if port.read(1) != b"0":
                continue
            rest = read_exactly(port, 31)
            assert rest[0:1] == b"1" and rest[1:2] == b" " and rest[-1:] == b" "
            vals = struct.unpack("<7f", rest[2:30])
            pos_m = np.array(vals[:3]) / 100.0
            assert nearest_sample_error(track, 1, pos_m, matrix_from_quaternion(vals[3:]))[0] < 1e-5
            got += 1
        command(port, b"c")


def test_covise_polled_ascii_path(running):
    track = small_track((1, 2), stylus=True)
    with running(track) as emu, open_port(emu.path) as port:
        for c in (b"\n", b"c", b"u", b"F", b"e1,0\r\n"):
            command(port, c, 0.01)
        for i in (1, 2):
            for c in (f"R{i}", f"O{i},2,11,16,1", f"H{i},1,0,0", f"l{i},1"):
                command(port, f"{c}\r\n".encode(), 0.01)
        port.reset_input_buffer()
        port.write(b"P")
        data = read_exactly(port, 2 * 56)
        for k in range(2):
            buf = data[56 * k:56 * (k + 1)]
            assert buf[:1] == b"0" and buf[-1:] == b"\n"
        recs = StreamParser(layouts={1: (2, 11, 16, 1), 2: (2, 11, 16, 1)}).feed(data)
        assert [r.station for r in recs] == [1, 2] and recs[0].values[16] in ((0.0,), (1.0,))


# --- stylus and frame modifiers ---------------------------------------------------------------------------------

def _stylus_track(press_from_s: float, press_to_s: float) -> SensorTrack:
    track = small_track((1,), duration_s=6.0)
    buttons = ((track.t >= press_from_s) & (track.t < press_to_s)).astype(int)
    return SensorTrack(track.t, track.stations, {1: buttons})


def test_stylus_press_polls_in_the_default_button_mode_and_repeats_while_held(running):
    with running(_stylus_track(0.5, 1.6), loop=False) as emu, open_port(emu.path, timeout_s=0.05) as port:
        data = read_for(port, 2.0 - emu.elapsed_s)
    recs = StreamParser().feed(data)
    # the press at 0.5 s, then every 40 cycles (0.333 s) while held: at 0.83, 1.17, 1.5 s
    assert len(recs) == 4 and all(r.station == 1 for r in recs)


def test_stylus_in_mouse_mode_only_reports_and_in_continuous_mode_toggles_output(running):
    with running(_stylus_track(0.5, 1.6), loop=False) as emu, open_port(emu.path, timeout_s=0.05) as port:
        command(port, b"e1,0\r", 0.0)
        assert read_for(port, 1.0 - emu.elapsed_s) == b""
        command(port, b"e1,1\r", 0.0)
        command(port, b"O1,2,16,1\r", 0.0)
        command(port, b"C", 0.0)  # at ~1.1 s, button still down: output runs until the next press
        data = read_for(port, 0.3)
        assert len(StreamParser(layouts={1: (2, 16, 1)}).feed(data)) > 25
    with running(_stylus_track(0.8, 1.0), loop=False) as emu, open_port(emu.path, timeout_s=0.05) as port:
        command(port, b"C", 0.0)
        stamped = []
        while emu.elapsed_s < 1.5:
            chunk = port.read(4096)
            stamped += [(emu.elapsed_s, r) for r in StreamParser().feed(chunk)] if chunk else []
    times = [t for t, _ in stamped]
    assert times and min(times) < 0.7 and not any(0.85 < t < 1.5 for t in times)  # the press at 0.8 s paused it


def test_tip_offset_alignment_and_boresight_change_the_reported_pose(running):
    t = np.arange(0.0, 2.0, 1 / 120)
    rot = np.tile(np.eye(3), (len(t), 1, 1))
    still = SensorTrack(t, {1: Poses(np.tile([0.254, 0.0, 0.0], (len(t), 1)), rot)})  # 10 in ahead
    layout = Layout((2, 4, 1), False)
    with running(still) as emu, open_port(emu.path) as port:
        def poll():
            port.write(b"P")
            return layout.decode(read_exactly(port, 47)).values
        assert poll()[2] == pytest.approx((10.0, 0.0, 0.0))
        command(port, b"N1,2,0,0\r")  # tip 2 in along the receiver's x
        assert poll()[2] == pytest.approx((12.0, 0.0, 0.0))
        command(port, b"N1,0,0,0\r")
        command(port, b"A1,5,0,0,5,10,0,0,0,0\r")  # origin (5,0,0), +X towards +Y, +Y towards -X
        v = poll()
        assert v[2] == pytest.approx((0.0, -5.0, 0.0), abs=0.01) and v[4] == pytest.approx((-90.0, 0.0, 0.0))
        command(port, b"R1\r")
        command(port, b"G1,30,0,0\r")
        command(port, b"B1\r")
        assert poll()[4] == pytest.approx((30.0, 0.0, 0.0))
        command(port, b"b1\r")
        assert poll()[4] == pytest.approx((0.0, 0.0, 0.0))
        command(port, b"I1,1\r")  # increment: a receiver that does not move is not reported again
        port.write(b"P")
        assert len(read_exactly(port, 47)) == 47
        port.write(b"P")
        assert read_exactly(port, 47, timeout_s=0.3) == b""


def test_vess_path_reads_lists_back_and_changes_baud(running):
    """VESS vsFastrak: stations from 'l1' (9 bytes), item sizes from the 'O1' readback split on spaces,
    'o' to change the line rate, binary polling, ^Y at shutdown."""
    track = small_track((1, 2))
    with running(track) as emu, open_port(emu.path) as port:
        port.write(b"l1\r")
        assert read_exactly(port, 9) == b"21l1100\r\n"
        command(port, b"O1,2,4,1\r")
        port.write(b"O1\r")
        assert [int(x) for x in read_line(port)[4:].split()] == [2, 4, 1]
        command(port, b"o192,N,8,0\r")
        assert emu.baud == 19200
        command(port, b"f")
        port.write(b"P")
        data = read_exactly(port, 2 * 29)
        recs = StreamParser(binary=True).feed(data)
        assert [r.station for r in recs] == [1, 2]
        command(port, b"\x19")
        port.write(b"S")
        assert read_exactly(port, 55, timeout_s=0.1) == b""  # self-test under way


def test_pylhemus_path_ascii_with_suspend_and_factory_reset(running):
    """pylhemus FastrakConnector: ^S, c, F to be quiet and ASCII; W, u, l1, alignment, hemisphere; 47-byte
    ASCII records; command errors read back as 'EC -n'."""
    track = small_track((1,))
    with running(track) as emu, open_port(emu.path) as port:
        for c in (b"\x13", b"c", b"F", b"W", b"u"):
            command(port, c, 0.01)
        port.write(b"l1\r")
        assert read_line(port) == b"21l1000\r\n"
        command(port, b"A1,0,0,0,200,0,0,0,200,0\r")
        command(port, b"H1,0,0,1\r")
        port.write(b"A1\r")
        assert read_line(port) == b"21A" + b"   0.00" * 3 + b" 200.00   0.00   0.00   0.00 200.00   0.00\r\n"
        port.write(b"P")
        rec = Layout((2, 4, 1), False).decode(read_exactly(port, 47))
        err_p, _ = nearest_sample_error(track, 1, np.array(rec.values[2]) / 100, matrix_from_euler_deg(*rec.values[4]))
        assert err_p < 1e-4  # centimetres after 'u'
        port.write(b"Q1,x\r")
        line = read_line(port)
        assert b"EC -2" in line


# --- the device model alone (no transport): time passed in, bytes out -------------------------------------------

def _model_stream(baud: int, seconds: float, stations=(1, 2, 3, 4)) -> list:
    from armnet.fastrak.device_model import FastrakDevice

    dev = FastrakDevice(small_track(stations), baud=baud)
    dev.power_on(0.0)
    dev.receive(b"f", 0.0)
    for s in stations:
        dev.receive(f"O{s},2,11,1\r".encode(), 0.0)
    dev.receive(b"C", 0.0)
    data = b""
    for t in np.arange(0.01, seconds, 0.01):  # a host reading every 10 ms
        dev.advance(float(t))
        data += dev.take_output()
    assert dev.stats.lost_unread == 0
    return StreamParser(binary=True, layouts={s: (2, 11, 1) for s in stations}).feed(data)


@pytest.mark.parametrize("baud", [115200, 57600, 38400, 19200, 9600, 4800])
def test_fair_station_order_at_any_baud(baud):
    """Every station keeps coming, in station order, at the same rate within one record: at full rate 30 Hz
    each, at a line too slow for 120 records/s a reduced rate (the rule and its [U] in device_model._cycle)."""
    recs = _model_stream(baud, 10.0)
    order = [r.station for r in recs]
    assert order == [1, 2, 3, 4] * (len(order) // 4) + [1, 2, 3, 4][:len(order) % 4]
    counts = [order.count(s) for s in (1, 2, 3, 4)]
    assert max(counts) - min(counts) <= 1 and min(counts) > 0
    if 33 * 10 / baud <= 1 / 120:  # a 33-byte record fits a cycle: 30 Hz each over 10 s
        assert min(counts) >= 299
    else:  # it does not (38400 baud and below): every station at the same reduced rate
        assert max(counts) < 299
