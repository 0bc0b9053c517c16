"""Input files (vehicle, scenario, mapping, DBC, cycle CSV) checked before a parser sees them.

A configuration file is a small UTF-8 text file. :func:`check_text_file` refuses, in one
line, what is not: a device or FIFO (``/dev/zero`` would be read until memory runs out), a
folder, a file larger than :data:`MAX_INPUT_BYTES`, and binary content (the line says where
the first undecodable byte is, never the bytes themselves). :func:`printable` makes any text
safe for such a line.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from hil.errors import ConfigError

__all__ = ["MAX_INPUT_BYTES", "check_text_file", "printable", "read_text_file"]

#: largest configuration file accepted (a DBC of a whole vehicle is well below 1 MiB)
MAX_INPUT_BYTES = 16 * 1024 * 1024


def printable(text: str, limit: int = 120) -> str:
    """``text`` with control and undecodable characters escaped, cut to ``limit`` chars."""
    out = "".join(
        c if c.isprintable() and c != "\ufffd" else c.encode("unicode_escape").decode("ascii")
        for c in text
    )
    return out if len(out) <= limit else out[: limit - 3] + "..."


_ALLOWED_CONTROLS = frozenset("\t\n\r\f")


def read_text_file(path: str | os.PathLike[str], what: str, encoding: str = "utf-8") -> str:
    """The text of a configuration file, or a one-line :class:`ConfigError`.

    Parameters
    ----------
    path:
        The file.
    what:
        What it is, first word of the error line ("scenario", "vehicle", "DBC").
    encoding:
        ``utf-8`` for TOML and CSV; DBC files are read as cantools reads them (``cp1252``).
    """
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError as err:
        raise ConfigError(f"{what}: {p}: cannot read: no such file") from err
    except OSError as err:
        raise ConfigError(f"{what}: {p}: cannot read: {err.strerror or err}") from err
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"{what}: {p}: is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{what}: {p}: not a regular file (a device, FIFO or socket)")
    if st.st_size > MAX_INPUT_BYTES:
        raise ConfigError(
            f"{what}: {p}: {st.st_size} bytes, larger than the {MAX_INPUT_BYTES} bytes "
            "a configuration file may have"
        )
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_INPUT_BYTES + 1)
    except OSError as err:
        raise ConfigError(f"{what}: {p}: cannot read: {err.strerror or err}") from err
    try:
        text = data.decode(encoding)
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{what}: {p}: not a {encoding} text file (undecodable byte at offset {err.start})"
        ) from err
    for k, c in enumerate(text):
        if (c < " " or c == "\x7f") and c not in _ALLOWED_CONTROLS:
            raise ConfigError(
                f"{what}: {p}: not a text file (control byte 0x{ord(c):02x} at character {k})"
            )
    return text


def check_text_file(path: str | os.PathLike[str], what: str, encoding: str = "utf-8") -> None:
    """:func:`read_text_file` for its checks only (the parser reads the file itself)."""
    read_text_file(path, what, encoding)
