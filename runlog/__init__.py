"""Run logs, the library below the application: the Parquet file of every control tick of a run
(`runlog.log`: its columns, writing, reading, checking) and the strict JSON the project writes
(`runlog.jsonout`). The viewer (`viz`) and the application (`digloop`) both read and write run
logs through it; it imports the controller's records and nothing of the simulator, the viewer or
the application.

``from runlog import read_run_log`` works for every name of `runlog.log`; they are loaded on
first use (PEP 562), so that importing `runlog.jsonout` alone, as a dig's printout does, does not
import pyarrow.
"""

from __future__ import annotations

_LOG_NAMES = frozenset({
    "ADDED_COLUMNS", "COLUMNS", "FORMAT", "MAX_ROWS", "MAX_VALUES", "SCHEMA", "VERSION", "RunLogError", "RunLogRecorder",
    "read_run_log", "table_meta", "tick_row", "write_run_log",
})


def __getattr__(name: str):
    if name in _LOG_NAMES:
        from . import log

        return getattr(log, name)
    if name == "strict_json":
        from .jsonout import strict_json

        return strict_json
    raise AttributeError(f"module 'runlog' has no attribute {name!r}")


__all__ = sorted(_LOG_NAMES | {"strict_json"})
