"""Polhemus FASTRAK: record codec, pyserial driver, background reader, and an emulated device with transports.

Public API (device units stay in records; :mod:`.sensor_poses` is the one place they become metres/matrices):

``armnet.fastrak.codec``
    ``Record(station, status, values, arrival_s)`` — one data record; ``values`` maps the ASCII item code
    (2 position, 4 Euler az/el/roll deg, 5/6/7 direction-cosine rows, 11 quaternion q0..q3, 16 stylus) to a
    tuple; binary/extended items (52, 54, 55-57, 61, 66) are reported under their ASCII code.
    ``Readback(kind, station, text, arrival_s)`` — a ``'2'`` record (S, l, O, H, E, ...).
    ``Layout(items, binary)`` — one station's record layout: ``length``, ``encode(...)``, ``decode(buf, start)``.
    ``StreamParser(binary, layouts, readback_kinds)`` — ``feed(bytes, arrival_s) -> [Record | Readback]``,
    ``flush_idle()``, ``set_layout(station, items)``, ``set_binary(b)``, ``counts``; never raises on input,
    resynchronises on the next header after garbage or a damaged record.
    ``parse_status``, ``parse_active_stations``, ``parse_output_list``, ``parse_hemisphere``, ``parse_error``.

``armnet.fastrak.client``
    ``FastrakClient(port, baud)`` — any pyserial URL or device. ``configure(items, units, binary, hemisphere,
    stations, reset_wait_s) -> DeviceSetup``; ``quiet()``, ``reset(wait_s)`` (^Y), ``status()``,
    ``active_stations()``, ``set_output_list``, ``set_hemisphere``, ``set_units``, ``set_binary``,
    ``start_continuous()``/``stop_continuous()``, ``poll()``, ``read()``, ``read_records(timeout_s)``,
    ``close()``. Raises ``FastrakError`` when the device does not answer as a FASTRAK.

``armnet.fastrak.reader``
    ``FastrakReader(port, mode="continuous"|"polled", items, units, binary, hemisphere, stations, watchdog_s,
    reset_wait_s, ...)`` — a thread owns the port. Non-blocking for the consumer (e.g. a Blender timer):
    ``latest_frame() -> dict[int, Record] | None``, ``drain_records() -> list[Record]``, ``stats``
    (``ReaderStats``: connected, rate_hz, frames, records, damaged, dropped, reconnects, stations, units,
    last_error, last_error_age_s), ``setup``, ``close()``. Reconnects by itself with escalating resets (as VRPN does).

``armnet.fastrak.frames``
    ``FrameAssembler(stations).add(record) -> frame | None``, ``complete_frames(records, stations)`` — the one rule
    for complete frames (reader, the Blender add-on's solver thread, the bake).

``armnet.fastrak.sensor_poses``
    ``records_to_poses(records, units) -> dict[int, Poses]`` (inches/cm -> metres; quaternion, direction
    cosines or Euler -> matrices), ``poses_to_values``, ``track_to_record_values(track, units)``,
    ``track_to_records(track, units, codes)`` (records a device would have sent for a SensorTrack).

``armnet.fastrak.device_model``
    ``FastrakDevice(track, connected, baud, busy_s, faults, ...)`` — the emulated FASTRAK as a pure model (no
    threads, no I/O) on its transport's clock: ``power_on(t)``, ``advance(t)``, ``receive(bytes, t)``,
    ``take_output()``, ``inject(kind, arg)``, ``stats``, ``sent_log``. Faults: :mod:`.faults`
    (``parse_faults("garbage@1:64,cable@3:0.5")``). Motion from :func:`armnet.commands.motion_source.load_motion`.

``armnet.fastrak.transports``
    ``url``: ``serial.serial_for_url("fastrak://?stations=4&motion=rot")`` — the device in process, on its own
    ``DeviceClock`` (registered with pyserial when this package is imported); ``register_device(device) -> url``.
    ``pty``: ``PtyTransport(device, link)`` on a pseudo-terminal (what VRPN opens);
    ``armnet.fastrak.emulator.Emulator(track, ..., link)`` is the two together: ``start() -> path``, ``stop()``.

``armnet.fastrak.clock``
    ``WALL`` (the host's clocks) and ``DeviceClock`` — what the client and reader wait on and stamp records with.

Command line: ``armnet emulate`` and ``armnet record`` (:mod:`armnet.commands`).
Transmitter frame everywhere: +X forward, +Y right, +Z down.
"""

from . import transports  # noqa: E402,F401 - registers the fastrak:// URL handler with pyserial
