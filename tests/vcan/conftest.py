"""Fixtures of the SocketCAN tier (``make test-vcan``); see :mod:`vcan_support`."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
from vcan_support import REPORT, require_vcan


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The SocketCAN channel; skips (fails under ``make test-vcan``) if it is unusable."""
    return require_vcan()


@pytest.fixture(scope="session")
def artifacts(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where this session's logs go (kept on the host when VCAN_ARTIFACTS is set)."""
    env = os.environ.get("VCAN_ARTIFACTS")
    if env:
        path = Path(env)
        path.mkdir(parents=True, exist_ok=True)
        return path
    return tmp_path_factory.mktemp("vcan")


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not REPORT:
        return
    tr = terminalreporter
    tr.section("SocketCAN tier figures")
    for line in REPORT.get("lines", []):
        tr.write_line(line)
    env = os.environ.get("VCAN_ARTIFACTS")
    if env:
        out = Path(env) / "report.json"
        data = {k: v for k, v in REPORT.items() if k != "lines"}
        out.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        tr.write_line(f"figures saved to {out}")
