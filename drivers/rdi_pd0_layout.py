"""Teledyne RDI PD0 section layouts, as data: one table per data type.

Each :class:`WireField` is (``name``, ``offset``, struct ``code``, ``n``, ``divisor``,
``default``, ``invalid``): the value is ``raw / divisor`` in the unit its name ends with
(``_m``, ``_deg``, ...), or the raw integer when ``divisor`` is None (names then say the
wire unit: ``_cm``, ``_mmps``); a raw value equal to ``invalid`` (the sensor's "no data"
sentinel) decodes as None; ``default`` is the raw value navd's encoder writes when the
message has none (``invalid`` first, where there is one). Offsets are 0-based from the
section's first byte (its ID); the RDI manuals number bytes from 1. Fields navd neither
reads nor writes are left out (their bytes are skipped on decode and written as zeros);
the comments name them.

A :class:`Layout` compiles a table once: one precompiled ``struct.Struct`` for the whole
section (``unpack_from``, pad bytes over the fields left out), the position of each field
in its tuple, and generated converters, so the hot path runs no per-field Python loop. A
section shorter than its layout is read zero-padded (the manuals' rule: fields are only
ever appended, so a shorter section is an older firmware's); :meth:`Layout.has` tells
whether a field was really on the wire.

Sources: WorkHorse "Commands and Output Data Format" guide (P/N 957-6156-00), section "PD0
Output Format": tables "Fixed Leader Data Format", "Variable Leader Data Format",
"Bottom-Track Data Format"; the Pioneer/Tasman/Pathfinder data types from the Pathfinder
DVL Guide (P/N 95B-6116-00, April 2018), "PD0 Output Data Format": Table 43 (0x5803),
Table 44 (0x5804), Table 45 (0x2013), each checked on the WHOI Pioneer ensemble
(``whoi-rdi-pd0-pioneer.bin``, docs/real-captures.md).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

__all__ = [
    "BOTTOM_TRACK",
    "BT_HIGH_RES",
    "BT_RANGE",
    "FIXED_LEADER",
    "NAV_PARAMS",
    "VARIABLE_LEADER",
    "WINRIVER_GGA",
    "WINRIVER_HDT",
    "WINRIVER_NMEA",
    "WINRIVER_TEXT_IDS",
    "WINRIVER_VTG",
    "Layout",
    "WireField",
]


class WireField(NamedTuple):
    """One field of a binary section (see the module docstring)."""

    name: str
    offset: int
    code: str  # one struct code, little-endian: B H h I i (u8 u16 i16 u32 i32)
    n: int = 1  # > 1: that many consecutive values, decoded as a tuple
    divisor: int | None = None  # value = raw / divisor; None: the raw integer
    default: Any = 0  # raw value the encoder writes when given none
    invalid: int | None = None  # raw value meaning "no data": decoded as None


class Layout:
    """A section layout compiled from its table.

    - ``struct``: one precompiled ``struct.Struct`` for the whole ``size``-byte section
      (pad bytes over what the table leaves out); its tuple is the section's *raw* values
      in offset order, ``n > 1`` fields flattened.
    - ``unpack(buf, off, length)``: that raw tuple for the section at ``buf[off:]`` of
      ``length`` bytes (zero-padded when shorter than ``size``).
    - ``at(name)``: the index of a single-valued field in the raw tuple; ``span(name)``:
      the slice of an ``n > 1`` field, ``span(first, last)`` from one field through another.
    - ``converter(*names)``: a function raw tuple -> the named fields' values (``raw /
      divisor`` for divided fields, None for the ``invalid`` sentinel, tuples for
      ``n > 1``), generated from the table so the hot path has no per-field loop: one
      expression per field, the arithmetic a hand-written reader would do.
    - ``decode(buf, off, length)``: every field as a dict (the readable, slower path);
      ``subset(*names)``: the layout of just those fields, for a decoder that needs few.
    - ``encode(values)``: pack a mapping of field name to value (physical value for
      divided fields, ``raw = round(value * divisor)``; raw otherwise; missing or None ->
      the field's ``invalid`` sentinel, else its ``default``) into ``size`` bytes;
      ValueError when a value does not fit.
    """

    def __init__(self, title: str, section_id: int, size: int, fields: Sequence[WireField]) -> None:
        self.title = title
        self.section_id = section_id
        self.fields = tuple(fields)
        self.names = tuple(f.name for f in self.fields)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"{title}: duplicate field names")
        ordered = sorted(self.fields, key=lambda f: f.offset)
        fmt, pos, n_raw = "<", 0, 0
        self._first: dict[str, int] = {}
        self._end: dict[str, int] = {}
        for f in ordered:
            if f.offset < pos:
                raise ValueError(f"{title}: {f.name} overlaps the field before it")
            if f.offset > pos:
                fmt += f"{f.offset - pos}x"
            fmt += f"{f.n}{f.code}" if f.n > 1 else f.code
            self._first[f.name] = n_raw
            n_raw += f.n
            pos = f.offset + struct.calcsize("<" + f.code) * f.n
            self._end[f.name] = pos
        if size < pos:
            raise ValueError(f"{title}: fields run past its {size} bytes")
        if size > pos:
            fmt += f"{size - pos}x"
        self.struct = struct.Struct(fmt)
        self.size = size
        self._by_name = {f.name: f for f in self.fields}
        self._order = tuple(f.name for f in ordered)
        self._all = self.converter(*self.names)

    def subset(self, *names: str) -> Layout:
        """The same section with only ``names`` (the rest read as pad bytes): a decoder's
        view, whose struct unpacks just the fields it uses."""
        return Layout(self.title, self.section_id, self.size, [self._by_name[n] for n in names])

    def end(self, name: str) -> int:
        """Offset just past field ``name``: a section holds it when at least this long."""
        return self._end[name]

    def has(self, name: str, length: int) -> bool:
        """Whether field ``name`` lies inside a section of ``length`` bytes."""
        return self._end[name] <= length

    def at(self, name: str) -> int:
        """Index of the single-valued field ``name`` in the raw tuple."""
        if self._by_name[name].n != 1:
            raise ValueError(f"{self.title} {name} has {self._by_name[name].n} values: use span")
        return self._first[name]

    def span(self, first: str, last: str | None = None) -> slice:
        """The raw tuple's slice holding field ``first`` (through field ``last``)."""
        end = self._by_name[last or first]
        return slice(self._first[first], self._first[end.name] + end.n)

    def unpack(self, buf: Any, off: int, length: int) -> tuple[Any, ...]:
        """The section's raw tuple (zero-padded when ``length < size``)."""
        if length >= self.size:
            return self.struct.unpack_from(buf, off)
        return self.struct.unpack_from(bytes(buf[off : off + length]).ljust(self.size, b"\0"))

    def converter(self, *names: str) -> Callable[[tuple[Any, ...]], tuple[Any, ...]]:
        """A generated function: raw tuple -> the values of ``names``, in that order."""
        exprs = []
        for name in names:
            f, i = self._by_name[name], self._first[name]
            if f.n > 1 and f.divisor is None and f.invalid is None:
                exprs.append(f"r[{i}:{i + f.n}]")
                continue
            items = []
            for k in range(i, i + f.n):
                item = f"r[{k}]" if f.divisor is None else f"r[{k}] / {f.divisor}"
                if f.invalid is not None:
                    item = f"(None if r[{k}] == {f.invalid} else {item})"
                items.append(item)
            exprs.append(items[0] if f.n == 1 else f"({', '.join(items)},)")
        ns: dict[str, Any] = {}
        exec(f"def convert(r):\n    return ({', '.join(exprs)},)\n", ns)
        convert: Callable[[tuple[Any, ...]], tuple[Any, ...]] = ns["convert"]
        return convert

    def decode(self, buf: Any, off: int, length: int) -> dict[str, Any]:
        """Every field of the section, by name (zero-padded when short)."""
        return dict(zip(self.names, self._all(self.unpack(buf, off, length)), strict=True))

    def encode(self, values: Mapping[str, Any]) -> bytes:
        flat: list[Any] = []
        for name in self._order:
            f = self._by_name[name]
            v = values.get(name)
            items = [v] if f.n == 1 else list(v) if v is not None else [None] * f.n
            if len(items) != f.n:
                raise ValueError(f"{self.title} {name}: {f.n} values, got {len(items)}")
            for item in items:
                if item is None:
                    flat.append(f.default if f.invalid is None else f.invalid)
                elif f.divisor is None:
                    flat.append(item)
                else:
                    flat.append(round(item * f.divisor))
        try:
            return self.struct.pack(*flat)
        except struct.error as exc:
            raise ValueError(f"PD0 field out of range: {exc}") from None


# --------------------------------------------------------------------------- leaders

#: Fixed leader (ID 0x0000), 59 bytes (58 before firmware 16.x: no beam angle byte).
#: Left out: CPU board serial number (42, 8 bytes), instrument serial number (54, u32)
#: and the spares; WorkHorse "Fixed Leader Data Format".
FIXED_LEADER = Layout(
    "Fixed Leader",
    0x0000,
    59,
    (
        WireField("section_id", 0, "H"),
        WireField("firmware_version", 2, "B", default=51),
        WireField("firmware_revision", 3, "B", default=41),
        # LSB: frequency bits 2:0, convex bit 3, sensor config 5:4, xdcr attached bit 6,
        # up bit 7; MSB: beam angle bits 1:0 (15/20/30/other), beams bits 7:4 (4 = Janus)
        WireField("system_config", 4, "H"),
        WireField("real_sim_flag", 6, "B"),
        WireField("lag_length", 7, "B", default=13),
        WireField("num_beams", 8, "B", default=4),
        WireField("num_cells", 9, "B"),  # WN
        WireField("pings_per_ensemble", 10, "H", default=1),  # WP
        WireField("cell_size_m", 12, "H", divisor=100),  # WS, cm on the wire
        WireField("blank_m", 14, "H", divisor=100, default=88),  # WF, cm on the wire
        WireField("profiling_mode", 16, "B", default=1),  # WM
        WireField("low_corr_threshold", 17, "B", default=64),  # WC
        WireField("code_repetitions", 18, "B", default=5),
        WireField("percent_good_min", 19, "B"),  # WG
        WireField("error_velocity_max_mmps", 20, "H", default=2000),  # WE
        WireField("ping_interval_min", 22, "B"),  # TP
        WireField("ping_interval_s", 23, "B"),
        WireField("ping_interval_cs", 24, "B", default=50),
        WireField("coordinate_transform", 25, "B"),  # EX: frame bits 4:3, tilts, 3-beam, bin map
        WireField("heading_alignment_cdeg", 26, "h"),  # EA
        WireField("heading_bias_cdeg", 28, "h"),  # EB
        WireField("sensor_source", 30, "B", default=0x7D),  # EZ
        WireField("sensors_available", 31, "B", default=0x3D),
        WireField("bin1_distance_m", 32, "H", divisor=100),  # cm on the wire
        WireField("transmit_pulse_cm", 34, "H", default=118),  # WT
        WireField("ref_layer_first_cell", 36, "B", default=1),  # WL
        WireField("ref_layer_last_cell", 37, "B", default=5),
        WireField("false_target_threshold", 38, "B", default=50),  # WA
        WireField("transmit_lag_cm", 40, "H", default=24),
        WireField("system_bandwidth", 50, "H"),  # WB
        WireField("system_power", 52, "B", default=255),  # CQ
        WireField("beam_angle_deg", 58, "B", divisor=1),  # 0 / absent: see system_config
    ),
)

#: Variable leader (ID 0x0080), 65 bytes on WorkHorse (57 on WorkHorse Navigators, which
#: have neither the pressure fields' tail nor the Y2K RTC; 77 on Pioneer: leak and
#: transmit status appended). Left out: minimum pre-ping wait (28, 3 bytes), heading /
#: pitch / roll standard deviations (31..33), ADC channels (34..41), error status word
#: (42, u32), pressure variance (52, u32); WorkHorse "Variable Leader Data Format".
VARIABLE_LEADER = Layout(
    "Variable Leader",
    0x0080,
    65,
    (
        WireField("section_id", 0, "H", default=0x0080),
        WireField("ensemble_lsb", 2, "H"),
        WireField("rtc_year", 4, "B"),  # 2-digit year
        WireField("rtc_month", 5, "B"),
        WireField("rtc_day", 6, "B"),
        WireField("rtc_hour", 7, "B"),
        WireField("rtc_minute", 8, "B"),
        WireField("rtc_second", 9, "B"),
        WireField("rtc_hundredths", 10, "B"),
        WireField("ensemble_msb", 11, "B"),  # ensemble number = lsb + 65536 * msb
        WireField("bit_result", 12, "H"),
        WireField("sound_speed_mps", 14, "H", divisor=1, default=1500),  # EC
        WireField("transducer_depth_m", 16, "H", divisor=10),  # ED, dm on the wire
        WireField("heading_deg", 18, "H", divisor=100),  # EH
        WireField("pitch_deg", 20, "h", divisor=100),  # EP
        WireField("roll_deg", 22, "h", divisor=100),  # ER
        WireField("salinity_ppt", 24, "H", divisor=1, default=35),  # ES
        WireField("temperature_c", 26, "h", divisor=100),  # ET
        # signed: RDI_7f79.000 reads small negatives at the surface (docs/real-captures.md)
        WireField("pressure_dbar", 48, "i", divisor=1000),  # daPa on the wire
        WireField("rtc_y2k_century", 57, "B"),
        WireField("rtc_y2k_year", 58, "B"),
        WireField("rtc_y2k_month", 59, "B"),
        WireField("rtc_y2k_day", 60, "B"),
        WireField("rtc_y2k_hour", 61, "B"),
        WireField("rtc_y2k_minute", 62, "B"),
        WireField("rtc_y2k_second", 63, "B"),
        WireField("rtc_y2k_hundredths", 64, "B"),
    ),
)
#: the variable leader's fields navd needs before it reads anything (through temperature)
VL_REQUIRED = 28

# --------------------------------------------------------------------------- bottom track

#: Bottom track (ID 0x0600), 85 bytes (81 on firmware before 5.3: no range MSBs). Velocity
#: slots are mm/s in the EX frame, -32768 = invalid; ranges are cm, LSB16 + 65536 * MSB,
#: 0 = no bottom; the reference layer (BL command) is dm. Left out: reserved (12, 4 bytes),
#: BT max depth (70), RSSI amplitudes (72..75), gain (76), reserved (81..84); WorkHorse
#: "Bottom-Track Data Format".
BOTTOM_TRACK = Layout(
    "Bottom Track",
    0x0600,
    85,
    (
        WireField("section_id", 0, "H", default=0x0600),
        WireField("pings_per_ensemble", 2, "H", default=1),  # BP
        WireField("reacquire_delay", 4, "H"),  # BD
        WireField("corr_mag_min", 6, "B", default=220),  # BC
        WireField("eval_amp_min", 7, "B", default=30),  # BA
        WireField("percent_good_min", 8, "B"),  # BG
        WireField("mode", 9, "B", default=5),  # BM
        WireField("error_velocity_max_mmps", 10, "H", default=1000),  # BE
        WireField("range_lsb_cm", 16, "H", n=4),
        WireField("velocity_mmps", 24, "h", n=4),
        WireField("correlation", 32, "B", n=4),
        WireField("eval_amplitude", 36, "B", n=4),
        WireField("percent_good", 40, "B", n=4),
        WireField("ref_layer_dm", 44, "H", n=3),  # min size, near, far boundary
        WireField("ref_velocity_mmps", 50, "h", n=4),
        WireField("ref_correlation", 58, "B", n=4),
        WireField("ref_intensity", 62, "B", n=4),
        WireField("ref_percent_good", 66, "B", n=4),
        WireField("range_msb", 77, "B", n=4),
    ),
)
#: the bottom-track fields a usable section must hold (through percent good)
BT_REQUIRED = 44

# --------------------------------------------------------------------------- Pioneer / Tasman

INT32_MIN = -(2**31)

#: Bottom-track high-resolution velocity (ID 0x5803), 70 bytes, Pathfinder DVL Guide
#: Table 43: per axis (EX frame) the bottom-track and water-mass velocity (0.01 mm/s) and
#: distance made good (0.01 mm), then the speed of sound. -2**31 marks an invalid value
#: (the water-mass velocities of the WHOI capture). Note, from the capture: these
#: velocities have the *opposite* sign to 0x0600's (+0.02295 here where 0x0600 says
#: -0.023 m/s, slot by slot): 0x5803 reports the instrument moving over a fixed bottom,
#: though the manual states no sign and says PD0 bottom track is "instrument stationary,
#: bottom moving"; WHOI's driver (ds_sensors rdidvl.cpp) found the same. The speed of
#: sound's unit is not in the table we could read: 1,500,000,000 on the wire where the
#: variable leader says 1500 m/s, so 1e-6 m/s.
BT_HIGH_RES = Layout(
    "BT High Resolution Velocity",
    0x5803,
    70,
    (
        WireField("section_id", 0, "H", default=0x5803),
        WireField("bt_velocity_mps", 2, "i", n=4, divisor=100_000, invalid=INT32_MIN),
        WireField("bt_dmg_m", 18, "i", n=4, divisor=100_000, invalid=INT32_MIN),
        WireField("wm_velocity_mps", 34, "i", n=4, divisor=100_000, invalid=INT32_MIN),
        WireField("wm_dmg_m", 50, "i", n=4, divisor=100_000, invalid=INT32_MIN),
        WireField("sound_speed_mps", 66, "I", divisor=1_000_000),
    ),
)

#: Bottom-track range (ID 0x5804), 41 bytes, Pathfinder DVL Guide Table 44 (0.1 mm units;
#: 0 = invalid): slant range along the instrument Z axis (>= 2 good beams on an axis),
#: the difference between the beam 1-2 and beam 3-4 estimates, the vertical range
#: (tilt-corrected, >= 3 good beams), percent good of the 4-beam / beam 1-2 / beam 3-4
#: solutions, then per beam the "raw range" (slant range along the beam x cos(beam
#: angle), i.e. the same vertical-per-beam quantity as 0x0600's ranges, at 0.1 mm), the
#: maximum bottom-detection filter output and amplitude. Signedness as WHOI's struct
#: (the three ranges i32, the beam ranges u32); the capture's values are all positive.
BT_RANGE = Layout(
    "BT Range",
    0x5804,
    41,
    (
        WireField("section_id", 0, "H", default=0x5804),
        WireField("slant_range_m", 2, "i", divisor=10_000, invalid=0),
        WireField("axis_delta_range_m", 6, "i", divisor=10_000),
        WireField("vertical_range_m", 10, "i", divisor=10_000, invalid=0),
        WireField("percent_good_4beam", 14, "B"),
        WireField("percent_good_beams12", 15, "B"),
        WireField("percent_good_beams34", 16, "B"),
        WireField("beam_range_m", 17, "I", n=4, divisor=10_000, invalid=0),
        WireField("max_bt_filter", 33, "B", n=4),
        WireField("max_bt_amplitude", 37, "B", n=4),
    ),
)

#: Navigation parameters (ID 0x2013), 85 bytes, Pathfinder DVL Guide Table 45 ("output
#: when the Precision Navigation feature is installed"): per beam the time from the trigger
#: to the bottom (units of 8 carrier cycles), the predicted single-ping bottom-track
#: standard deviation (mm/s), the shallow-mode flag, per beam the time to the water-mass
#: layer, the range to the water-mass cell (carrier cycles), the water-track standard
#: deviation (mm/s), then per beam the bottom-track and water-track time of validity (µs;
#: with CX0, before the first byte of the PD0 output). navd knows the layout but does not
#: use it yet (the decoder skips the section as a known type).
NAV_PARAMS = Layout(
    "Navigation Parameters",
    0x2013,
    85,
    (
        WireField("section_id", 0, "H", default=0x2013),
        WireField("time_to_bottom_8cycles", 2, "I", n=4),
        WireField("bt_std_dev_mps", 18, "H", n=4, divisor=1000),
        WireField("shallow_mode", 26, "B"),
        WireField("time_to_water_mass_8cycles", 27, "I", n=4),
        WireField("range_to_water_mass_cycles", 43, "H"),
        WireField("wt_std_dev_mps", 45, "H", n=4, divisor=1000),
        WireField("bt_time_of_validity_s", 53, "I", n=4, divisor=1_000_000),
        WireField("wt_time_of_validity_s", 69, "I", n=4, divisor=1_000_000),
    ),
)

# --------------------------------------------------------------------------- WinRiver II NMEA

#: WinRiver II NMEA block (ID 0x2022), one sentence per block, many per ensemble: the
#: block header, then ``size`` bytes of sentence. ``sentence_id``: 104 GGA, 105 VTG, 106
#: DBT, 107 HDT as binary structures (below); 204-207 the same sentences as text;
#: 100-103 an older binary form. ``delta_time_s``: the ensemble's time minus the
#: sentence's arrival (winriver02.PD0: the GGA WinRiver copies into the ensemble's 0x2101
#: block is always the one with |delta| < 0.1 s, later GGAs have smaller deltas). As
#: USGS QRev (``Classes/Pd0TRDI.py``) and dolfyn (``dolfyn/io/rdi.py``,
#: ``read_winriver2``) read them; 104 checked on winriver02.PD0 (611 GGA blocks).
WINRIVER_NMEA = Layout(
    "WinRiver NMEA",
    0x2022,
    14,
    (
        WireField("section_id", 0, "H", default=0x2022),
        WireField("sentence_id", 2, "H"),
        WireField("size", 4, "H"),  # bytes after delta_time_s
        WireField("delta_time_s", 6, "d"),
    ),
)

#: Sentence 104, GGA, 57 bytes after the block header: the address (``$GPGGA`` + NUL),
#: the UTC time of day as text (``hhmmss.ss`` + NUL), latitude / longitude as doubles in
#: unsigned degrees with their hemisphere letters, then quality, satellites, HDOP,
#: altitude (m, MSL), geoid separation (m), DGPS age (s) as float32 with unit letters, and
#: the DGPS station id.
WINRIVER_GGA = Layout(
    "WinRiver GGA",
    104,
    57,
    (
        WireField("address", 0, "7s", default=b""),
        WireField("utc_time_of_day", 7, "10s", default=b""),
        WireField("lat_deg", 17, "d"),
        WireField("lat_hemisphere", 25, "c", default=b"N"),
        WireField("lon_deg", 26, "d"),
        WireField("lon_hemisphere", 34, "c", default=b"E"),
        WireField("quality", 35, "B"),
        WireField("num_sats", 36, "B"),
        WireField("hdop", 37, "f"),
        WireField("alt_msl_m", 41, "f"),
        WireField("alt_unit", 45, "c", default=b"M"),
        WireField("geoid_sep_m", 46, "f"),
        WireField("geoid_unit", 50, "c", default=b"M"),
        WireField("dgps_age_s", 51, "f"),
        WireField("dgps_station", 55, "H"),
    ),
)

#: Sentence 105, VTG, 28 bytes: address, true and magnetic course (deg), speed in knots and
#: km/h (float32, each with its unit letter), the FAA mode letter. Not on a capture.
WINRIVER_VTG = Layout(
    "WinRiver VTG",
    105,
    28,
    (
        WireField("address", 0, "7s", default=b""),
        WireField("course_true_deg", 7, "f"),
        WireField("true_letter", 11, "c", default=b"T"),
        WireField("course_magnetic_deg", 12, "f"),
        WireField("magnetic_letter", 16, "c", default=b"M"),
        WireField("speed_kn", 17, "f"),
        WireField("knots_letter", 21, "c", default=b"N"),
        WireField("speed_kmh", 22, "f"),
        WireField("kmh_letter", 26, "c", default=b"K"),
        WireField("mode", 27, "c", default=b"A"),
    ),
)

#: Sentence 107, HDT, 16 bytes: address, heading (deg true, double), ``T``. Not on a capture.
WINRIVER_HDT = Layout(
    "WinRiver HDT",
    107,
    16,
    (
        WireField("address", 0, "7s", default=b""),
        WireField("heading_deg", 7, "d"),
        WireField("true_letter", 15, "c", default=b"T"),
    ),
)

#: WinRiver text NMEA blocks: a u16 byte count, then the sentence as text (winriver02.PD0:
#: ``$GPGGA,...`` with CR LF and no checksum; an empty GGA is stored without its address).
#: IDs as QRev names them; navd reads the sentence's own address, not the ID.
WINRIVER_TEXT_IDS: dict[int, str] = {
    0x2100: "DBT",
    0x2101: "GGA",
    0x2102: "VTG",
    0x2103: "GSA",
    0x2104: "HDT",
}
