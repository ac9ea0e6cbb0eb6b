"""navd outputs: formatters (what to send) and transports (where to send it).

- :mod:`navd.outputs.nmea`: :class:`NmeaFormatter`, a Solution -> NMEA 0183 sentences.
  Its target sentences (navd's position as a HiPAP transponder, a Posidonia beacon, a
  radar target, an AIS report): :mod:`navd.outputs.survey`.
- :mod:`navd.outputs.json`: :class:`JsonFormatter`, a Solution -> one JSON datagram, and
  the 1 Hz status datagram.
- :mod:`navd.outputs.mavlink`: :class:`MavlinkFormatter`, GPS_INPUT (or the vision
  path), HEARTBEAT and the origin for an autopilot: *ticked* (``tick(now, solution)``, at
  its own rate on the daemon's clock) rather than sent per solution.
- :mod:`navd.outputs.transports`: :class:`UdpOutput`, :class:`TcpServerOutput`,
  :class:`SerialOutput`, :class:`TcpClientOutput`, :class:`MavlinkOutput` (``async
  start()``, ``send(bytes)`` that never blocks or raises, ``async close()``, ``stats``)
  and :class:`RateLimiter`.

An output target of the configuration is built from two tables: :data:`FORMATTERS` by its
``format`` and :data:`TRANSPORTS` by its ``transport`` (:func:`build_formatter`,
:func:`build_output`). A new format or transport is a class with ``from_config`` and a row.
A formatter's module is imported when a target of its format is built (the MAVLink one
brings pymavlink's dialect: 11 MB and ~20 ms that a daemon without an autopilot link does
not need).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

from navd.config import OutputConfig
from navd.outputs.json import JsonFormatter
from navd.outputs.nmea import NmeaFormatter
from navd.outputs.transports import (
    TRANSPORTS,
    MavlinkOutput,
    Output,
    OutputStats,
    RateLimiter,
    SerialOutput,
    TcpClientOutput,
    TcpServerOutput,
    UdpOutput,
    build_output,
)
from navd.solution import ShipPose, Solution

if TYPE_CHECKING:
    from navd.outputs.mavlink import MavlinkFormatter


class Formatter(Protocol):
    """What the pipeline needs of a formatter."""

    #: whether :meth:`solution` wants the per-sensor summary (computed only if one does)
    wants_sensors: ClassVar[bool]
    #: True: :meth:`status` is sent only to targets with ``status: true`` (JSON); False:
    #: to every target of the format (NMEA's no-fix sentences)
    status_opt_in: ClassVar[bool]

    def solution(
        self, sol: Solution, sensors: Mapping[str, Any] | None = None,
        ship: ShipPose | None = None,
    ) -> bytes:
        """The bytes sent for one solution; ``ship``: the ship at ``sol.t_valid``, given to a
        formatter whose ``wants_ship`` is true (else None)."""
        ...

    def status(
        self,
        t_unix: float,
        mode: str | None = None,
        sensors: Mapping[str, Any] | None = None,
        counters: Mapping[str, Any] | None = None,
        **sections: Any,
    ) -> list[bytes]:
        """The status report as the messages (datagrams) that carry it; [] for none."""
        ...


#: the config's ``format`` -> the module and class of its formatter (built from the target
#: by ``from_config``; :func:`formatter_class`)
FORMATTERS: dict[str, tuple[str, str]] = {
    "nmea": ("navd.outputs.nmea", "NmeaFormatter"),
    "json": ("navd.outputs.json", "JsonFormatter"),
    "mavlink": ("navd.outputs.mavlink", "MavlinkFormatter"),
}


def formatter_class(fmt: str) -> Any:
    """The formatter class of the config's ``format`` (its module imported now)."""
    module, name = FORMATTERS[fmt]
    return getattr(importlib.import_module(module), name)


def __getattr__(name: str) -> Any:
    """``MavlinkFormatter``, imported when asked for (module doc)."""
    if name == "MavlinkFormatter":
        return formatter_class("mavlink")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def is_ticked(fmt: object) -> bool:
    """Does ``fmt`` send on the daemon's clock (``tick(now, solution)``) rather than per
    solution (:class:`MavlinkFormatter`)?"""
    return bool(getattr(fmt, "ticked", False))


def build_formatter(target: OutputConfig, source: str | None = None) -> Formatter:
    """The formatter of one configured output target (``source``: the vehicle's name)."""
    fmt: Formatter = formatter_class(target.format).from_config(target, source)
    return fmt


__all__ = [
    "FORMATTERS",
    "TRANSPORTS",
    "Formatter",
    "JsonFormatter",
    "MavlinkFormatter",
    "MavlinkOutput",
    "NmeaFormatter",
    "Output",
    "OutputStats",
    "RateLimiter",
    "SerialOutput",
    "TcpClientOutput",
    "TcpServerOutput",
    "UdpOutput",
    "build_formatter",
    "build_output",
    "is_ticked",
]
