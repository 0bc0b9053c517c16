"""Errors raised by the plant package for bad input (never for physical states)."""

from __future__ import annotations

__all__ = ["VehicleFileError"]


class VehicleFileError(ValueError):
    """A vehicle file that cannot be used: syntax, unknown/missing key, wrong type, range.

    Parameters
    ----------
    file:
        The file as the user named it (``"reference.toml"`` for a built-in, else the path).
    key:
        Dotted path of the key (``"clutch.outer_radius_m"``, ``"driveline.gear_ratios[1]"``,
        or ``"turbo"`` for a whole section), ``None`` for file-level problems such as a TOML
        syntax error.
    message:
        What is wrong, in the forms of :mod:`plant.schema`, e.g. ``"2.0 outside 0.05..0.25 m"``.

    ``str(err)`` reads ``"reference.toml: clutch.outer_radius_m: 2.0 outside 0.05..0.25 m"``,
    the form every TOML file of the project uses.
    """

    def __init__(self, file: str, key: str | None, message: str) -> None:
        self.file = file
        self.key = key
        self.message = message
        super().__init__(str(self))

    @property
    def section(self) -> str | None:
        """The TOML section named by ``key`` (``None`` for file-level errors)."""
        return None if self.key is None else self.key.split(".", 1)[0].split("[", 1)[0]

    def __str__(self) -> str:
        if self.key is None:
            return f"{self.file}: {self.message}"
        return f"{self.file}: {self.key}: {self.message}"

    def __reduce__(self) -> tuple[type[VehicleFileError], tuple[str, str | None, str]]:
        # keep pickling (multiprocessing) working with the custom __init__
        return (type(self), (self.file, self.key, self.message))
