"""``results.jsonl``: one JSON record per finished run, appended as runs finish.

Each line is written, flushed and fsync'ed before the next run is waited for, so a Ctrl-C, a
kill or a power cut loses no finished run. A line cut short by a kill mid-write is dropped
(and cut off the file) when the file is opened again. When a key appears twice (a run that
ended in an error, run again by ``--resume``), the last record counts.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from hil.errors import ConfigError

__all__ = ["ResultsFile"]


class ResultsFile:
    """Append-only JSON-lines file of run records, keyed by ``record["key"]``."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def exists(self) -> bool:
        return self.path.exists() and self.path.stat().st_size > 0

    def load(self) -> dict[str, dict[str, Any]]:
        """Records by key (the last of each key); a torn last line is cut off the file."""
        if not self.path.exists():
            return {}
        data = self.path.read_bytes()
        good = data.rfind(b"\n") + 1  # everything after the last newline is a torn write
        if good < len(data):
            with open(self.path, "r+b") as fh:
                fh.truncate(good)
                fh.flush()
                os.fsync(fh.fileno())
        out: dict[str, dict[str, Any]] = {}
        for n, line in enumerate(data[:good].splitlines(), start=1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                out[rec["key"]] = rec
            except (ValueError, KeyError, TypeError) as err:
                raise ConfigError(f"{self.path}:{n}: not a run record ({err})") from err
        return out

    def append(self, record: dict[str, Any]) -> None:
        """Write one record as one line, durably (flush + fsync)."""
        line = json.dumps(record, separators=(",", ":")) + "\n"
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
