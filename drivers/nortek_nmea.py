"""Nortek DVL1000 / DVL500 ASCII output: the ``$PNORBT7`` / ``$PNORBT9`` bottom-track and
``$PNORWT7`` / ``$PNORWT9`` water-track sentences (Nortek data formats DF356-DF359 and
DF406-DF409): streaming decoder and byte-exact encoder.

Layouts (docs/protocols.md, Nortek ASCII): the field lists of pynmea2's Nortek module
(``Knio/pynmea2`` ``pynmea2/types/proprietary/nor.py``, which names Nortek's data-format
numbers); the binary record's conventions apply (``drivers/nortek.py``): -32.768 marks an
invalid velocity, 0 an invalid distance, a FOM of 10 or more no estimate.

- ``7``: ping time (UNIX s), DT1 (trigger to the centre of the echo, s), DT2 (the
  sentence's output to the centre of the echo, s), velocity X, Y, Z (m/s), FOM (m/s),
  vertical distance per beam 1-4 (m).
- ``9``: the same, then battery (V), sound speed (m/s), pressure, temperature (°C) and the
  status word (``0x`` hex; the binary record's bits: 12-14 X/Y/Z velocity valid).
  The pressure's unit is not in the field list; Nortek's other NMEA sentences give dBar
  [?]: it is reported as ``pressure_dbar``.

Messages: ``9`` gives a :class:`DvlEnsemble` (sound speed, temperature, pressure, ping
time) then the :class:`DvlVelocity`; ``7`` only the velocity. ``kind`` is ``"bottom"``
(``PNORBT``) or ``"water"`` (``PNORWT``); frame and sign as the binary record: the DVL's
own motion in its XYZ frame (``vel_frame = "instrument"``, not negated). ``sigma_mps`` =
the FOM, at least half its last printed digit (the examples print 2 decimals: a FOM of
``0.00`` says "below 0.005 m/s", not 0). An invalid sound speed refuses the velocity as
in ``drivers/nortek.py``. The other Nortek sentences (``$PNORBT0`` per beam,
``$PNORBT4`` speed and direction, ``$PNORWT4``, current-profile ``$PNORC/$PNORS/$PNORI``)
are counted (``unknown:<address>``) and skipped; pynmea2's ``$PNORBT4`` example has a wrong checksum
(0x3D computed, 09 printed).

Time of validity, option ``clock``: ``"rx"`` (default) ``t_rx + DT2 - latency_s`` (DT2
outside [-10, 0] s: ``t_rx - latency_s``, counted ``nortek.dt2_invalid``); ``"sensor"``
the ping time.
"""

from __future__ import annotations

from typing import Any, ClassVar

from drivers.base import Field, NmeaLineDecoder, fast_new, finite_float, nmea_frame, parse_fields
from drivers.messages import DvlEnsemble, DvlVelocity, Message
from drivers.nortek import FOM_INVALID, INVALID_VELOCITY, check_options

__all__ = ["SENTENCES", "NortekNmeaDecoder", "encode", "encode_sentence"]


def _hex(s: str) -> int:
    if not (s[:2] in ("0x", "0X") and 3 <= len(s) <= 10):
        raise ValueError(f"not a 0x status word: {s[:12]!r}")
    return int(s[2:], 16)


_f = finite_float
#: the ``7`` fields, then the ``9`` additions: (name, converter, nullable) + output format
FIELDS7: tuple[Field, ...] = (
    ("ping_time_unix", _f, False), ("dt1_s", _f, False), ("dt2_s", _f, False),
    ("vx_mps", _f, False), ("vy_mps", _f, False), ("vz_mps", _f, False),
    ("fom_mps", _f, False), ("d1_m", _f, False), ("d2_m", _f, False), ("d3_m", _f, False),
    ("d4_m", _f, False),
)  # fmt: skip
FIELDS9: tuple[Field, ...] = (*FIELDS7,
    ("battery_v", _f, False), ("sound_speed_mps", _f, False), ("pressure_dbar", _f, False),
    ("temperature_c", _f, False), ("status", _hex, False),
)  # fmt: skip
#: output formats, field by field (as pynmea2's examples print them)
FORMATS9 = ("{:.4f}", "{:.3f}", "{:.3f}", "{:.4f}", "{:.4f}", "{:.4f}", "{:.2f}", "{:.2f}",
            "{:.2f}", "{:.2f}", "{:.2f}", "{:.1f}", "{:.1f}", "{:.1f}", "{:.1f}", "0x{:08X}")
#: address -> (kind, field table)
SENTENCES: dict[str, tuple[str, tuple[Field, ...]]] = {
    "PNORBT7": ("bottom", FIELDS7),
    "PNORBT9": ("bottom", FIELDS9),
    "PNORWT7": ("water", FIELDS7),
    "PNORWT9": ("water", FIELDS9),
}
_XYZ_VALID = 0x7000  # status bits 12-14: X, Y, Z1 velocity valid
_new_velocity = fast_new(DvlVelocity)
_new_ensemble = fast_new(DvlEnsemble)


class NortekNmeaDecoder(NmeaLineDecoder):
    """``$PNORBT7/9``, ``$PNORWT7/9`` -> DvlVelocity (+ DvlEnsemble for ``9``).

    Options: ``clock`` (``"rx"``: ``t_rx + DT2 - latency_s``; ``"sensor"``: the ping
    time), ``min_sound_speed_mps`` / ``max_sound_speed_mps`` (``9`` only: outside, the
    velocity is refused), ``latency_s``, ``require_checksum``.
    """

    name: ClassVar[str] = "nortek_nmea"

    def __init__(
        self,
        clock: str = "rx",
        min_sound_speed_mps: float = 1300.0,
        max_sound_speed_mps: float = 1700.0,
        latency_s: float = 0.0,
        require_checksum: bool = True,
    ) -> None:
        super().__init__(latency_s=latency_s, require_checksum=require_checksum)
        check_options(clock, min_sound_speed_mps, max_sound_speed_mps)
        self.clock = clock
        self.min_sound_speed_mps = float(min_sound_speed_mps)
        self.max_sound_speed_mps = float(max_sound_speed_mps)

    def _sentence(self, fields: list[str], t_rx: float) -> list[Message]:
        entry = SENTENCES.get(fields[0])
        if entry is None:
            self.stats.unknown_records += 1
            self.stats.count(f"unknown:{fields[0][:8]}")
            return []
        kind, table = entry
        if len(fields) - 1 != len(table):
            raise ValueError(f"{fields[0]} has {len(fields) - 1} fields, need {len(table)}")
        v = parse_fields(table, fields[1:])
        fom = fields[7].strip()
        dot = fom.find(".")
        if "e" not in fom.lower():  # a FOM printed "0.00" is "below 0.005", not exact
            v["fom_mps"] = max(v["fom_mps"], 0.5 * 10.0 ** -(len(fom) - dot - 1 if dot >= 0 else 0))
        return self._messages(kind, v, t_rx)

    def _messages(self, kind: str, v: dict[str, Any], t_rx: float) -> list[Message]:
        stats = self.stats
        ping = v["ping_time_unix"]
        if self.clock == "sensor":
            t_valid = ping
        elif -10.0 <= v["dt2_s"] <= 0.0:
            t_valid = t_rx + v["dt2_s"] - self.latency_s
        else:
            stats.count("nortek.dt2_invalid")
            t_valid = t_rx - self.latency_s
        out: list[Message] = []
        ok = True
        status = v.get("status")
        if status is not None:
            c = v["sound_speed_mps"]
            if not self.min_sound_speed_mps <= c <= self.max_sound_speed_mps:
                ok = False
                stats.invalid_values += 1
                stats.count("nortek.sound_speed_invalid")
            out.append(_new_ensemble(
                t_rx, t_valid, None, "instrument", None, None, None, v["temperature_c"], None,
                c, None, v["pressure_dbar"], ping, None, None, None, None, None, None, None,
                None, None,
            ))  # fmt: skip
        bad = INVALID_VELOCITY
        rep = tuple(None if x == bad else x for x in (v["vx_mps"], v["vy_mps"], v["vz_mps"]))
        valid = ok and None not in rep and (status is None or status & _XYZ_VALID == _XYZ_VALID)
        fom = v["fom_mps"]
        rng = tuple(d if d > 0.0 else None for d in (v["d1_m"], v["d2_m"], v["d3_m"], v["d4_m"]))
        good = [d for d in rng if d is not None]
        out.append(_new_velocity(
            t_rx, t_valid, kind, "instrument", (*rep, None), rep if valid else None,
            "instrument", None, rng if ok else None,
            sum(good) / len(good) if ok and good else None, None, None, None, None,
            fom if valid and 0.0 <= fom < FOM_INVALID else None,
        ))  # fmt: skip
        return out


def encode_sentence(address: str, values: dict[str, Any]) -> bytes:
    """``$<address>,<fields>*hh`` from the field values (the names of the address's table),
    in the formats of pynmea2's examples: the inverse of the decoder's field parse."""
    try:
        _kind, table = SENTENCES[address]
    except KeyError:
        raise ValueError(f"unknown sentence {address!r}; valid: {', '.join(SENTENCES)}") from None
    vals = [values[name] for name, _c, _n in table]
    if any(v is None for v in vals):
        raise ValueError(f"{address} needs every field of its table")
    text = ",".join(f.format(x) for f, x in zip(FORMATS9, vals))  # noqa: B905
    if "nan" in text or "inf" in text:
        raise ValueError(f"not encodable: {text[:60]!r}")
    return nmea_frame(f"{address},{text}")


def encode(
    msg: Message,
    ensemble: DvlEnsemble | None = None,
    *,
    dt1_s: float = 0.0,
    battery_v: float = 24.0,
    status: int | None = None,
) -> bytes:
    """A :class:`DvlVelocity` (instrument frame) -> ``$PNORBT7`` / ``$PNORWT7``, or with
    its ``ensemble`` ``$PNORBT9`` / ``$PNORWT9`` (sound speed, pressure, temperature; the
    status word: ``status``, else the X/Y/Z valid bits 12-14 and their FOM bits 16-18
    from the message). Ping time = the ensemble's ``rtc_unix`` or ``t_valid``; DT2 =
    ``t_valid - t_rx``; invalid values -32.768 / 0 / FOM 10."""
    if not isinstance(msg, DvlVelocity) or msg.vel_frame != "instrument":
        raise ValueError("a $PNORBT/$PNORWT sentence holds an instrument-frame DvlVelocity")
    if msg.kind not in ("bottom", "water"):
        raise ValueError(f"kind must be bottom or water, got {msg.kind!r}")
    bad = INVALID_VELOCITY
    vel = msg.vel_mps or tuple(bad if x is None else x for x in msg.reported_mps[:3])
    fom = msg.sigma_mps if msg.vel_mps is not None and msg.sigma_mps is not None else 10.0
    rng = [0.0 if d is None else d for d in (msg.range_m or (None,) * 4)]
    ping = ensemble.rtc_unix if ensemble is not None and ensemble.rtc_unix is not None else (
        msg.t_valid)
    vals: list[Any] = [ping, dt1_s, msg.t_valid - msg.t_rx, *vel, fom, *rng]
    address = "PNORBT" if msg.kind == "bottom" else "PNORWT"
    if ensemble is None:
        address += "7"
    else:
        address += "9"
        if status is None:
            status = (0x7000 if msg.vel_mps is not None else 0) | (
                0x70000 if msg.vel_mps is not None and msg.sigma_mps is not None else 0)
        vals += [battery_v, ensemble.sound_speed_mps, ensemble.pressure_dbar,
                 ensemble.temperature_c, status]  # fmt: skip
    names = [name for name, _c, _n in SENTENCES[address][1]]
    return encode_sentence(address, dict(zip(names, vals)))  # noqa: B905
