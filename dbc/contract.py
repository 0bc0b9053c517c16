"""Loading the DBC contract and answering questions about it.

The DBC file is the single source of truth; this module only reads it. The shipped
file ``mhev.dbc`` is package data, loaded with :mod:`importlib.resources`.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib import resources

import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from .errors import ContractError

__all__ = [
    "CONTRACT_FILE",
    "Contract",
    "clear_contract_cache",
    "cycle_time_s",
    "frame_ids_owned_by",
    "load_contract",
    "messages_received_by",
    "messages_sent_by",
    "read_contract",
]

CONTRACT_FILE = "mhev.dbc"
"""Name of the shipped DBC file inside the ``dbc`` package."""

_MS_PER_S = 1000.0


def _as_nodes(nodes: str | Iterable[str]) -> tuple[str, ...]:
    return (nodes,) if isinstance(nodes, str) else tuple(nodes)


@dataclass(frozen=True, eq=False)
class Contract:
    """A loaded DBC contract.

    Parameters
    ----------
    source : str
        Where the contract came from (file path, or the package data name); used in
        error messages.
    database : cantools.database.can.Database
        The parsed database (strict mode).
    """

    source: str
    database: Database

    # -- messages -------------------------------------------------------------------
    @property
    def message_names(self) -> tuple[str, ...]:
        """All message names, ordered by frame ID."""
        return tuple(m.name for m in sorted(self.database.messages, key=lambda m: m.frame_id))

    @property
    def nodes(self) -> tuple[str, ...]:
        """All node names, in file order."""
        return tuple(n.name for n in self.database.nodes)

    def message(self, name: str) -> DbcMessage:
        """The cantools message `name`.

        Raises
        ------
        ContractError
            If the contract has no such message.
        """
        try:
            return self.database.get_message_by_name(name)
        except KeyError:
            raise ContractError(f"{self.source}: no message {name!r}") from None

    def message_by_id(self, frame_id: int) -> DbcMessage | None:
        """The cantools message with 11-bit `frame_id`, or None."""
        try:
            return self.database.get_message_by_frame_id(frame_id)
        except KeyError:
            return None

    def _message_attribute(self, name: str, attribute: str) -> object | None:
        attrs = self.message(name).dbc
        if attrs is None or attribute not in attrs.attributes:
            return None
        return attrs.attributes[attribute].value

    # -- timing ---------------------------------------------------------------------
    @property
    def baudrate_bps(self) -> int:
        """Bus bit rate from the network attribute ``Baudrate``, bit/s."""
        dbc = self.database.dbc
        if dbc is None or "Baudrate" not in dbc.attributes:
            raise ContractError(f"{self.source}: network attribute 'Baudrate' is missing")
        return int(dbc.attributes["Baudrate"].value)

    def cycle_time_s(self, name: str) -> float:
        """Transmission period of message `name` from ``GenMsgCycleTime``, s.

        Raises
        ------
        ContractError
            If the message has no positive cycle time.
        """
        cycle_ms = self.message(name).cycle_time
        if cycle_ms is None or cycle_ms <= 0:
            raise ContractError(f"{self.source}: message {name!r} has no GenMsgCycleTime")
        return cycle_ms / _MS_PER_S

    # -- nodes ----------------------------------------------------------------------
    def sender(self, name: str) -> str:
        """The single sending node of message `name`."""
        senders = self.message(name).senders
        if len(senders) != 1:
            raise ContractError(
                f"{self.source}: message {name!r} must have exactly one sender, has {senders}"
            )
        return str(senders[0])

    def receivers(self, name: str) -> tuple[str, ...]:
        """Receiving nodes of message `name` (union over its signals), sorted."""
        return tuple(sorted(self.message(name).receivers))

    def _check_nodes(self, nodes: tuple[str, ...]) -> None:
        unknown = [n for n in nodes if n not in self.nodes]
        if unknown:
            raise ContractError(
                f"{self.source}: unknown node(s) {unknown}; the contract has {list(self.nodes)}"
            )

    def messages_sent_by(self, nodes: str | Iterable[str]) -> tuple[str, ...]:
        """Names of the messages sent by `nodes`, ordered by frame ID."""
        wanted = _as_nodes(nodes)
        self._check_nodes(wanted)
        return tuple(n for n in self.message_names if set(self.message(n).senders) & set(wanted))

    def messages_received_by(self, nodes: str | Iterable[str]) -> tuple[str, ...]:
        """Names of the messages received by `nodes`, ordered by frame ID."""
        wanted = _as_nodes(nodes)
        self._check_nodes(wanted)
        return tuple(n for n in self.message_names if self.message(n).receivers & set(wanted))

    def frame_ids_owned_by(self, nodes: str | Iterable[str]) -> frozenset[int]:
        """Frame IDs of the messages sent by `nodes` (e.g. the ones the bench emulates)."""
        return frozenset(self.message(n).frame_id for n in self.messages_sent_by(nodes))

    # -- E2E ------------------------------------------------------------------------
    def e2e_profile(self, name: str) -> str | None:
        """Value of the message attribute ``E2EProfile`` (e.g. ``"P01"``), or None."""
        value = self._message_attribute(name, "E2EProfile")
        return None if value in (None, "") else str(value)

    def e2e_data_id(self, name: str) -> int:
        """The message attribute ``E2EDataID``.

        Raises
        ------
        ContractError
            If the attribute is not set on the message.
        """
        value = self._message_attribute(name, "E2EDataID")
        if value is None:
            raise ContractError(f"{self.source}: message {name!r} has no E2EDataID attribute")
        return int(str(value))

    @staticmethod
    def crc_signal(name: str) -> str:
        """Name of the E2E CRC signal of message `name`."""
        return f"{name}_CRC"

    @staticmethod
    def counter_signal(name: str) -> str:
        """Name of the E2E counter signal of message `name`."""
        return f"{name}_Counter"


def _parse(source: str, load: Callable[[], object]) -> Contract:
    try:
        database = load()
    # cantools' DBC parser raises assorted exception types on malformed input
    # (ParseError, KeyError, ValueError, ...); this is the boundary where they all
    # become one ContractError naming the file.
    except Exception as err:
        raise ContractError(f"{source}: cannot load DBC: {type(err).__name__}: {err}") from err
    if not isinstance(database, Database):
        raise ContractError(f"{source}: not a CAN database")
    return Contract(source=source, database=database)


def read_contract(path: str | os.PathLike[str] | None = None) -> Contract:
    """Parse the DBC contract afresh (no cache); see :func:`load_contract`.

    Parameters
    ----------
    path : str or os.PathLike or None
        A user DBC file; None for the shipped ``mhev.dbc``.

    Returns
    -------
    Contract
        The parsed contract.

    Raises
    ------
    ContractError
        If the file is missing or does not parse; the message names the file and
        quotes the cantools error.
    """
    if path is None:
        package = __package__ or "dbc"
        text = resources.files(package).joinpath(CONTRACT_FILE).read_text(encoding="utf-8")
        return _parse(
            f"{CONTRACT_FILE} (package data)",
            functools.partial(
                cantools.database.load_string, text, database_format="dbc", strict=True
            ),
        )
    source = os.fspath(path)
    if not os.path.isfile(source):
        raise ContractError(f"{source}: no such DBC file")
    return _parse(
        source,
        functools.partial(cantools.database.load_file, source, database_format="dbc", strict=True),
    )


@functools.lru_cache(maxsize=16)
def _load_cached(path: str | None) -> Contract:
    return read_contract(path)


def load_contract(path: str | os.PathLike[str] | None = None) -> Contract:
    """Load the DBC contract once per path (cached) and return it.

    Parameters
    ----------
    path : str or os.PathLike or None
        A user DBC file; None for the shipped ``mhev.dbc`` (package data, read with
        :mod:`importlib.resources`).

    Returns
    -------
    Contract
        The parsed contract; the same object for the same path until
        :func:`clear_contract_cache`.

    Raises
    ------
    ContractError
        If the file is missing or does not parse.
    """
    return _load_cached(None if path is None else os.path.abspath(os.fspath(path)))


def clear_contract_cache() -> None:
    """Forget loaded contracts (e.g. after a user DBC file was edited)."""
    _load_cached.cache_clear()


def cycle_time_s(message_name: str, contract: Contract | None = None) -> float:
    """Period of `message_name` from the DBC, s (default contract if None)."""
    return (contract or load_contract()).cycle_time_s(message_name)


def messages_sent_by(
    nodes: str | Iterable[str], contract: Contract | None = None
) -> tuple[str, ...]:
    """Messages sent by `nodes`, ordered by frame ID (default contract if None)."""
    return (contract or load_contract()).messages_sent_by(nodes)


def messages_received_by(
    nodes: str | Iterable[str], contract: Contract | None = None
) -> tuple[str, ...]:
    """Messages received by `nodes`, ordered by frame ID (default contract if None)."""
    return (contract or load_contract()).messages_received_by(nodes)


def frame_ids_owned_by(
    nodes: str | Iterable[str], contract: Contract | None = None
) -> frozenset[int]:
    """Frame IDs of messages sent by `nodes` (default contract if None)."""
    return (contract or load_contract()).frame_ids_owned_by(nodes)
