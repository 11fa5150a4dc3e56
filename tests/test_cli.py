"""The ``armnet`` command line: every subcommand's module exists and builds its parser; ``emulate`` and
``record`` end to end."""

from __future__ import annotations

import argparse
import collections
import contextlib
import importlib
import os
import subprocess
import sys

import pytest

from armnet.cli import COMMANDS, main
from armnet.fastrak.reader import FastrakReader
from armnet.takes import open_take
from conftest_fastrak import read_exactly, running_emulator, small_track, wait_for


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_subcommand_has_its_module(name):
    module = importlib.import_module(COMMANDS[name][0])
    parser = argparse.ArgumentParser(prog=f"armnet {name}")
    module.add_arguments(parser)
    assert callable(module.run)


def test_help_lists_every_subcommand():
    out = subprocess.run([sys.executable, "-m", "armnet", "--help"], capture_output=True, text=True, check=True)
    for name in COMMANDS:
        assert name in out.stdout


# --- armnet emulate: one stdout line, the stable link ------------------------------------------------------------

def _emulate(tmp_path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "TMPDIR": str(tmp_path)}  # the default link goes to <tmp>/armnet-fastrak-<uid>
    return subprocess.Popen([sys.executable, "-m", "armnet", "emulate", "--busy-s", "0.2", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def test_emulate_prints_one_line_the_link_a_host_reopens_after_a_cable_pull(tmp_path):
    proc = _emulate(tmp_path, "--stations", "2", "--seconds", "30", "--faults", "cable@1.0:0.5")
    try:
        path = proc.stdout.readline().strip()
        assert path == str(tmp_path / f"armnet-fastrak-{os.getuid()}")  # predictable, not the bare pty
        assert os.path.islink(path) and os.readlink(path).startswith("/dev/pts/")
        reader = FastrakReader(path, items=(2, 11, 1), command_gap_s=0.005, watchdog_s=0.5, retry_delay_s=0.05)
        try:
            wait_for(lambda: reader.stats.reconnects >= 1, what="a reconnect after the cable pull")
            frames = reader.stats.frames
            wait_for(lambda: reader.stats.frames >= frames + 20, what="frames through the reopened link")
        finally:
            reader.close()
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=20)
    assert out == "", "stdout holds exactly one line: the link"
    assert "/dev/pts/" in err and not os.path.lexists(path)  # the bare pty on stderr; the link gone at exit


def test_emulate_link_option_and_a_link_in_use(tmp_path):
    link = tmp_path / "my-fastrak"
    proc = _emulate(tmp_path, "--link", str(link), "--seconds", "0.5")
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0 and out == f"{link}\n", err
    first = _emulate(tmp_path, "--seconds", "30")
    try:
        assert first.stdout.readline().strip()
        second = _emulate(tmp_path, "--seconds", "30")
        out, err = second.communicate(timeout=30)
        assert second.returncode == 2 and out == "" and "--link" in err  # never steals a running emulator's link
    finally:
        first.terminate()
        first.communicate(timeout=20)


# --- armnet record: the same body over the in-process URL and over a pty ----------------------------------------

@pytest.mark.parametrize("transport", ["url", "pty"])
def test_record_five_seconds_of_four_stations(tmp_path, transport):
    """``armnet record --port "fastrak://?stations=4" --seconds 5``: all four stations at 30 Hz each, counted on
    the records' clock (the device's for the URL, so load cannot change the take)."""
    out = tmp_path / "B-rand-1.take"
    with contextlib.ExitStack() as stack:
        if transport == "url":
            port = "fastrak://?stations=4"
        else:
            port = stack.enter_context(running_emulator(small_track(), transport="pty", busy_s=0.2)).path
        assert main(["record", "--port", port, "--seconds", "5", "--out", str(out)]) == 0
    take = open_take(out)
    recs = take.to_records()
    per_station = collections.Counter(r.station for r in recs)
    assert sorted(per_station) == [1, 2, 3, 4] and take.stations == {1: "torso", 2: "head", 3: "right_hand",
                                                                      4: "left_hand"}
    # 30 Hz x 5 s, within one record; the pty's device runs on the wall clock, where a stall at the window's
    # edge can move a record or two across it
    slack = 1 if transport == "url" else 3
    assert all(abs(n - 150) <= slack for n in per_station.values()), per_station
    assert max(per_station.values()) - min(per_station.values()) <= 1
    span = recs[-1].arrival_s - recs[0].arrival_s
    assert 4.9 < span < 5.0


def test_a_fastrak_url_without_a_pty_is_a_fastrak():
    """``serial.serial_for_url`` itself opens the in-process device (any OS): the status record of a FASTRAK."""
    import serial

    import armnet.fastrak  # noqa: F401 - registers fastrak:// with pyserial

    with serial.serial_for_url("fastrak://?stations=2&motion=rot&pace=free", timeout=0.5) as port:
        port.write(b"S")
        status = read_exactly(port, 55)
    assert status.startswith(b"21S") and status.endswith(b"\r\n") and b"1.1.7" in status


def test_the_fastrak_package_is_a_leaf():
    """armnet.fastrak imports nothing from the takes, the motions, mocap, the virtual sensors or the commands
    (the fastrak:// URL's motion loader is named by a string, imported only when a URL asks for a motion)."""
    import ast
    from pathlib import Path

    import armnet.fastrak

    root = Path(armnet.fastrak.__file__).parent
    banned = ("armnet.takes", "armnet.motion", "armnet.mocap", "armnet.virtual_sensors", "armnet.commands")
    found = []
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else []
            found += [f"{path.name}: {n}" for n in names if n.startswith(banned)]
    assert not found
