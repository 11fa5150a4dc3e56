"""The live session, split along its seams: :mod:`.state` (the one session, :data:`STATE`, and status messages),
:mod:`.calibration` (settings, users, the stage anchor), :mod:`.device` (connect, the emulator, the main-thread
tick and its timer), :mod:`.live` (model, solver thread, writing the rig) and :mod:`.recording` (takes). The rest
of the add-on and the tests use it as one module: ``from . import session`` and ``session.connect(...)``.
"""

from __future__ import annotations

from .calibration import (calibration_from_settings, calibration_to_settings, ensure_anchor, frame_poses, load_user,
                          measurements_from_settings, save_user, upright_from_device, user_file, users_dir,
                          wrist_pivot_from_take)
from .device import (TIMER_INTERVAL_S, _start_emulator, _timer_fn, connect, device_stats, disconnect,
                     emulated_stations, ensure_timer, live_tick, shutdown)
from .live import (SolveThread, _apply_frame, build_solver, frame_detail, load_model, model_info, rebind_after_undo,
                   rig_alive, rig_gone, solve_frame, start_live, stop_live, swap_model, write_result)
from .recording import start_recording, stop_recording, takes_dir
from .state import (ADDON, CONNECT_TIMEOUT_DEVICE_S, CONNECT_TIMEOUT_S, EMULATOR, GIL_SWITCH_S,
                    LIVE_PARTS, LOST_TIMEOUT_S, STATE, STATION_PARTS, TAKE_UNITS, UPPER_ARMS, Device, Live, Recording,
                    SessionError, State, notify, prefs)

__all__ = [
    "_apply_frame", "_start_emulator", "_timer_fn", "ADDON", "build_solver", "calibration_from_settings",
    "calibration_to_settings", "connect", "CONNECT_TIMEOUT_DEVICE_S", "CONNECT_TIMEOUT_S", "Device", "device_stats",
    "disconnect", "emulated_stations", "EMULATOR", "ensure_anchor", "ensure_timer", "frame_detail", "frame_poses",
    "GIL_SWITCH_S", "Live", "LIVE_PARTS", "live_tick", "load_model", "load_user", "LOST_TIMEOUT_S",
    "measurements_from_settings", "model_info", "notify", "prefs", "rebind_after_undo", "Recording", "rig_alive",
    "rig_gone", "save_user", "SessionError", "shutdown", "solve_frame", "SolveThread", "start_live",
    "start_recording", "State", "STATE", "STATION_PARTS", "stop_live", "stop_recording", "swap_model", "TAKE_UNITS",
    "takes_dir", "TIMER_INTERVAL_S", "UPPER_ARMS", "upright_from_device", "user_file", "users_dir",
    "wrist_pivot_from_take", "write_result"]
