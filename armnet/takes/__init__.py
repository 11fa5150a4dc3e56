"""Capture takes: the raw FASTRAK stream with the calibration and labels that interpret it (``docs/takes.md``).

Split along its seams: :mod:`armnet.takes.format` (the schema, row layout, labels, checksums),
:mod:`armnet.takes.writer` (:class:`TakeWriter`, :func:`write_take_from_track`) and :mod:`armnet.takes.reader`
(:func:`open_take`, :class:`Take`); the public names of all three are importable from ``armnet.takes``.
"""

from __future__ import annotations

from armnet.takes.format import (
    ASCII_CODE,
    CHECKSUM_KEY,
    CHECKSUMS_SINCE,
    DEFAULT_CODES,
    DEVICE_UNITS,
    END_FILE,
    EVENT_CHECK,
    EVENT_SEQ,
    EVENTS_FILE,
    FORMAT_ITEMS,
    HAS_DEVICE_TIME,
    HAS_EULER,
    HAS_POS,
    HAS_QUAT,
    HAS_STYLUS,
    HEADER_FILE,
    ITEM_COLUMNS,
    MAX_TORN_ROWS,
    RECORD_DTYPE,
    RECORDS_FILE,
    RECORDS_FILE_HEADER,
    RECORDS_MAGIC,
    RECORDS_VERSION,
    ROW_SYNC,
    SCHEMA,
    SCHEMA_VERSION,
    TAKE_SUFFIX,
    UNIT_ALIASES,
    UNITS_TO_M,
    TakeError,
    TakeLabels,
    dtype_from_header,
    take_units,
    with_checksum,
)
from armnet.takes.reader import Take, open_take, read_events, read_header
from armnet.takes.writer import RecordWindow, TakeWriter, records_to_rows, write_take_from_track

__all__ = [
    "ASCII_CODE", "CHECKSUM_KEY", "CHECKSUMS_SINCE", "DEFAULT_CODES", "DEVICE_UNITS", "dtype_from_header",
    "END_FILE", "EVENT_CHECK", "EVENT_SEQ", "EVENTS_FILE", "FORMAT_ITEMS", "HAS_DEVICE_TIME", "HAS_EULER",
    "HAS_POS", "HAS_QUAT", "HAS_STYLUS", "HEADER_FILE", "ITEM_COLUMNS", "MAX_TORN_ROWS", "open_take", "read_events",
    "read_header", "RECORD_DTYPE", "RECORDS_FILE", "RECORDS_FILE_HEADER", "RECORDS_MAGIC", "RecordWindow",
    "records_to_rows",
    "RECORDS_VERSION", "ROW_SYNC", "SCHEMA", "SCHEMA_VERSION", "Take", "TAKE_SUFFIX", "take_units", "TakeError",
    "TakeLabels", "TakeWriter", "UNIT_ALIASES", "UNITS_TO_M", "with_checksum", "write_take_from_track"]
