"""One exception tree for the CAN contract.

Wire data never raises (the parser returns :class:`dbc.parser.Rejected`); these
exceptions are for programming errors and bad configuration: a DBC file that does
not load or lacks what the codec needs, and records that cannot be encoded.
"""

from __future__ import annotations

__all__ = ["ContractError", "EncodeError"]


class ContractError(Exception):
    """The contract (DBC file) or its use is invalid.

    Raised, for instance, when the DBC file is missing, does not parse (the message
    names the file and quotes the cantools error), or lacks a message, signal or
    attribute the codec relies on.
    """


class EncodeError(ContractError):
    """A record cannot be encoded into a frame.

    Parameters
    ----------
    message : str
        Name of the CAN message, as spelled in the DBC.
    signal : str or None
        Name of the offending signal, as spelled in the DBC, if one is to blame.
    reason : str
        What is wrong, e.g. ``"value nan is not finite"``.
    """

    def __init__(self, message: str, signal: str | None, reason: str) -> None:
        where = message if signal is None else f"{message}.{signal}"
        super().__init__(f"cannot encode {where}: {reason}")
        self.message = message
        self.signal = signal
        self.reason = reason

    def __reduce__(self) -> tuple[type[EncodeError], tuple[str, str | None, str]]:
        return type(self), (self.message, self.signal, self.reason)
