"""Teledyne RDI PD0 binary ensembles: streaming decoder and byte-exact encoder.

Layouts from the WorkHorse "Commands and Output Data Format" guide, section "PD0 Output
Format" (header, fixed leader, variable leader, velocity and bottom-track tables), and,
for the Pioneer / Tasman / Pathfinder data types, the Pathfinder DVL Guide (April 2018),
"PD0 Output Data Format" Tables 43-45. The section layouts are tables, in
:mod:`drivers.rdi_pd0_layout`; offsets are 0-based from the start of each section (the
manuals number bytes from 1), all little-endian. The bottom track's conversion to a
message (both ways) is :mod:`drivers.rdi_pd0_bottom`; the NMEA that WinRiver II writes
into its PD0 files, :mod:`drivers.rdi_pd0_nmea` (see :class:`Pd0Decoder`).

- Header: ``7F 7F | nbytes u16 | spare u8 | N u8 | N x u16 offsets`` (offsets counted
  from byte 0 of the ensemble). ``nbytes`` counts every byte up to, not including, the
  2-byte checksum that follows.
- **Checksum** = ``sum(bytes[0:nbytes]) & 0xFFFF``. The manual says "modulo 65535"; that
  is a typo: every real capture obeys modulo 65536 (checked on all of them).
- WorkHorse ensembles end with 2 reserved bytes before the checksum, inside ``nbytes``:
  the offset table therefore makes the *last* section 2 bytes longer than its table (the
  "87-byte" bottom track of fw 51.41 is the documented 85 bytes + these 2; the 148-byte
  percent-good of RDI_test01 is 2 + 36*4 + 2). The Pioneer ensemble has none (its last
  section, 0x2013, runs to ``nbytes`` at its documented 85 bytes). Section lengths are
  therefore always taken from the offset table and only the fields that fit are read.
- ``7F 79`` records (undocumented, seen interleaved in RDI_7f79.000) follow the same
  header/checksum rule; they are recognised, skipped and counted (``pd0.7f79``).

Framing: find ``7F``; require ``7F``/``79`` next; sanity-check ``nbytes`` (``>= 6 + 2N``,
``<= max_ensemble_bytes``) and the offset table (increasing, inside the ensemble); wait for
``nbytes + 2`` bytes; verify the checksum; on any failure advance ONE byte and search again.
A valid ensemble is consumed whole, so ``7F 7F`` pairs inside payloads (40 of them in
RDI_withBT.000) never cause a desync.

Messages per ensemble, in this order: :class:`DvlEnsemble` (leaders); a
:class:`DvlVelocity` ``kind="water"`` from the bottom-track section's reference layer
(the water-mass velocity, WorkHorse "BT Ref Layer Velocity", bytes 51-58, layer set by
the BL command in bytes 45-50) when the layer is configured (far > near) and any of its
beams is valid; a :class:`DvlVelocity` ``kind="bottom"`` when a bottom-track section
(0x0600) is present; a :class:`DvlWaterProfile` when a velocity section (0x0100) is
present; then the GNSS messages of its embedded NMEA blocks (WinRiver II). The water
velocity comes first so that a consumer handling the bottom track already has the water
track of the same ping. The one real capture with a reference layer (RDI_withBT.000) has
it configured (BL80,160,240 dm) and every one of its velocities invalid, so it yields no
water velocity; the sign convention (water relative to the instrument, like the bottom)
is the manual's, not yet checked on a capture.

Pioneer / Tasman: when an ensemble also carries the bottom-track high-resolution velocity
(0x5803, 0.01 mm/s) and bottom-track range (0x5804, 0.1 mm per beam), they are preferred
over 0x0600's (mm/s, cm) for the bottom track's velocity slots and ranges; correlation,
amplitude and percent good still come from 0x0600 (which must be present). The capture
shows 0x5803's velocities with the opposite sign to 0x0600's (the instrument moving, see
:data:`~drivers.rdi_pd0_layout.BT_HIGH_RES`): they are negated into ``reported_mps``, so
``reported_mps`` always has 0x0600's sign whichever section gave it. 0x5803's water-mass
velocity is not used (no capture with a valid one to check its sign against), nor are
the navigation parameters (0x2013, a known type, skipped).

Sign: PD0 bottom-track velocity is the velocity of the *bottom relative to the
instrument* ("the PD0 output data format assumes that the instrument is stationary and
the bottom is moving", Pathfinder DVL Guide, "Special Output Data Formats"; checked
against GPS on winriver01.PD0), so the vehicle's velocity ``vel_mps`` is its negative.
``reported_mps`` keeps the four slots as on the wire (m/s; 0x5803's negated, above).
Beam-frame data is converted to the instrument frame with :func:`beam_to_instrument`.

BT range: the PD0 bottom-track range is the *vertical* range per beam (the firmware has
already applied the beam angle, not pitch/roll: "vertical range from the ADCP to the sea
bottom as determined by each beam. This vertical range does not consider the effects of
pitch and roll", RDI field description as quoted in the OOI parameter PD1168; 0x5804's
beam ranges are the same quantity: "slant range along beam multiplied by cos(Janus)").
So ``altitude_m`` is the mean of the valid beam ranges, along the instrument axis, with
no further ``cos(beam angle)`` factor (which would count the beam angle twice).
"""

from __future__ import annotations

import dataclasses
import math
import operator
import struct
import zlib
from collections.abc import Sequence
from datetime import UTC, date, datetime
from functools import lru_cache
from typing import Any, ClassVar

from drivers.base import Decoder, fast_new
from drivers.messages import DvlEnsemble, DvlVelocity, DvlWaterProfile, Message, OptVec4
from drivers.rdi_pd0_bottom import (
    FRAME_INDEX,
    FRAMES,
    INVALID_VEL,
    SHIP_LEVEL,
    beam_to_instrument,
    bottom_track_from_wire,
    bottom_track_message,
    instrument_to_beam,
    make_bottom_track,
    mps_table,
    wire_ranges,
    wire_slots,
)
from drivers.rdi_pd0_layout import (
    BOTTOM_TRACK,
    BT_HIGH_RES,
    BT_RANGE,
    BT_REQUIRED,
    FIXED_LEADER,
    VARIABLE_LEADER,
    VL_REQUIRED,
    WINRIVER_TEXT_IDS,
)
from drivers.rdi_pd0_nmea import EmbeddedNmea, winriver_section
from drivers.seawater import sound_speed_mps

__all__ = [
    "DEFAULT_MAX_ENSEMBLE_BYTES",
    "FRAMES",
    "REF_LAYER_DM",
    "SECTION_IDS",
    "SOUND_SPEED_RANGE_MPS",
    "SOUND_SPEED_TOLERANCE_MPS",
    "Pd0Decoder",
    "beam_to_instrument",
    "bottom_track_from_wire",
    "checksum",
    "encode",
    "encode_ensemble",
    "frame_sections",
    "instrument_to_beam",
    "make_bottom_track",
    "min_sound_speed_mps",
]

# --------------------------------------------------------------------------- protocol tables

#: Data-type IDs (u16 LE at the start of each section) [WorkHorse "PD0 Output Format";
#: Pathfinder DVL Guide Tables 43-45]. Known but unused types are skipped silently;
#: anything else counts as ``unknown_records``.
SECTION_IDS: dict[int, str] = {
    0x0000: "fixed_leader",
    0x0080: "variable_leader",
    0x0100: "velocity",
    0x0200: "correlation",
    0x0300: "echo_intensity",
    0x0400: "percent_good",
    0x0500: "status",
    0x0600: "bottom_track",
    0x5803: "bt_high_res_velocity",  # Pioneer / Tasman / Pathfinder
    0x5804: "bt_range",
    0x2013: "navigation_parameters",  # known (NAV_PARAMS), not used
    0x2022: "winriver_nmea",  # WinRiver II
    **{sid: f"winriver_{kind.lower()}" for sid, kind in WINRIVER_TEXT_IDS.items()},
}
_FL, _VL, _VEL, _BT = 0x0000, 0x0080, 0x0100, 0x0600
_BT_HR, _BT_RNG = 0x5803, 0x5804
_WR_NMEA = 0x2022


#: System configuration MSB bits 1:0 -> beam angle (deg); 3 = "other" (then only FL
#: byte 58 tells) [WorkHorse PD0 fixed leader, system configuration table].
_CONFIG_BEAM_ANGLE: dict[int, float] = {0: 15.0, 1: 20.0, 2: 30.0}
_BEAM_ANGLE_CONFIG: dict[float, int] = {v: k for k, v in _CONFIG_BEAM_ANGLE.items()}
_CONVEX_BIT = 0x0008  # system configuration LSB bit 3: 1 = convex, 0 = concave [dolfyn]
_EX_3BEAM = 0x02  # EX bit 1: 3-beam solutions allowed
_EX_TILTS = 0x04  # EX bit 2: tilts used (ship frame: levelled, ``vel_frame`` ship_level)


#: Default bound on ``nbytes``. A 128-cell, 4-beam WorkHorse ensemble with every standard
#: data type (8 offsets: header 22, FL 59, VL 65, velocity 2+128*8, correlation, echo,
#: percent-good and status 4*(2+128*4), bottom track 85, 2 reserved) is 3,315 bytes; the
#: WinRiver II ensembles of winriver02.PD0 reach 7,293 bytes (68 data types, 60 of them
#: NMEA blocks), so 8,192. Instruments configured beyond that need ``max_ensemble_bytes``
#: raised (at most 65,535, the field's range).
DEFAULT_MAX_ENSEMBLE_BYTES = 8192

_HDR = struct.Struct("<BBHBB")
#: the reference layer navd's encoder writes with a water velocity (BL80,160,240 dm, the
#: layer RDI_withBT.000 was recorded with)
REF_LAYER_DM = (80, 160, 240)
_U16 = struct.Struct("<H")
_ALL_INVALID = (INVALID_VEL,) * 4

#: section lengths from which a (later-added) field is on the wire
_FL_HAS_BIN1 = FIXED_LEADER.end("bin1_distance_m")  # 34
#: EZ (sensor source) bit 4: the heading is the transducer's own heading sensor's
#: [WorkHorse fixed leader, "Sensor Source"]
_EZ_HEADING = 0x10
_FL_HAS_BEAM_ANGLE = FIXED_LEADER.end("beam_angle_deg")  # 59
_VL_HAS_PRESSURE = VARIABLE_LEADER.end("pressure_dbar")  # 52
_VL_HAS_Y2K = VARIABLE_LEADER.end("rtc_y2k_hundredths")  # 65

# what the decoder reads of each section (subsets of the tables: pad bytes elsewhere),
# and where each field sits in the raw tuple
_VL_READ = VARIABLE_LEADER.subset(*VARIABLE_LEADER.names[1:])  # all but the section ID
_VL_SIZE, _VL_UNPACK = _VL_READ.size, _VL_READ.struct.unpack_from
_VL_ENS_LSB = _VL_READ.at("ensemble_lsb")
_VL_ENS_MSB = _VL_READ.at("ensemble_msb")
_VL_BIT = _VL_READ.at("bit_result")
_VL_RTC = _VL_READ.span("rtc_year", "rtc_hundredths")
_VL_RTC_Y2K = _VL_READ.span("rtc_y2k_century", "rtc_y2k_hundredths")
_BT_READ = BOTTOM_TRACK.subset(
    "range_lsb_cm",
    "velocity_mmps",
    "correlation",
    "eval_amplitude",
    "percent_good",
    "ref_layer_dm",
    "ref_velocity_mmps",
    "ref_correlation",
    "ref_intensity",
    "ref_percent_good",
    "range_msb",
)
_BT_SIZE, _BT_UNPACK = _BT_READ.size, _BT_READ.struct.unpack_from
_BT_RANGE_LSB = _BT_READ.span("range_lsb_cm")
_BT_RANGE_MSB = _BT_READ.span("range_msb")
_BT_VEL = _BT_READ.span("velocity_mmps")
_BT_CORR = _BT_READ.span("correlation")
_BT_AMP = _BT_READ.span("eval_amplitude")
_BT_PG = _BT_READ.span("percent_good")
_BT_REF_LAYER = _BT_READ.span("ref_layer_dm")
_BT_REF_VEL = _BT_READ.span("ref_velocity_mmps")
_BT_REF_CORR = _BT_READ.span("ref_correlation")
_BT_REF_INT = _BT_READ.span("ref_intensity")
_BT_REF_PG = _BT_READ.span("ref_percent_good")
_HR_NEEDS = BT_HIGH_RES.end("bt_velocity_mps")  # 18 bytes
_HR_BT_VEL = BT_HIGH_RES.converter("bt_velocity_mps")
_BR_NEEDS = BT_RANGE.end("beam_range_m")  # 33 bytes
_BR_BEAM_RANGE = BT_RANGE.converter("beam_range_m")

_new_profile = fast_new(DvlWaterProfile)

#: DvlEnsemble's fields, in order: t_rx, t_valid, ensemble_number, coordinate_frame; eight
#: the variable leader fills, picked from its table by name; rtc_unix, bit_result; eight
#: derived from the fixed leader (a tuple the decoder keeps per fixed leader). This check
#: keeps the groups and the dataclass in step; ``fast_new(groups=...)`` makes the
#: constructor that takes the two groups as tuples.
_ENSEMBLE_FIELDS = tuple(f.name for f in dataclasses.fields(DvlEnsemble))
_VL_TO_ENSEMBLE = _VL_READ.converter(*_ENSEMBLE_FIELDS[4:12])
_FL_TO_ENSEMBLE = (
    "firmware",
    "beam_angle_deg",
    "convex",
    "cell_size_m",
    "num_cells",
    "bin1_distance_m",
    "blank_m",
    "num_beams",
    "heading_alignment_deg",
    "heading_bias_deg",
    "heading_from_sensor",
)
if _ENSEMBLE_FIELDS[12:] != ("rtc_unix", "bit_result", *_FL_TO_ENSEMBLE):
    raise TypeError("DvlEnsemble's fields moved: update the groups in drivers.rdi_pd0")


_make_ensemble = fast_new(
    DvlEnsemble,
    groups=[
        "t_rx", "t_valid", "ensemble_number", "coordinate_frame", ("leader", 8), "rtc_unix",
        "bit_result", ("fixed", len(_FL_TO_ENSEMBLE)),
    ],
)  # fmt: skip
_NO_FL = (None,) * len(_FL_TO_ENSEMBLE)
_NO_VL = (None,) * 8
_PRESSURE_IN_LEADER = _ENSEMBLE_FIELDS[4:12].index("pressure_dbar")
_SOS_AT = _ENSEMBLE_FIELDS[4:12].index("sound_speed_mps")
_TEMP_AT = _ENSEMBLE_FIELDS[4:12].index("temperature_c")
_SAL_AT = _ENSEMBLE_FIELDS[4:12].index("salinity_ppt")

#: EC (speed of sound) range of the RDI manuals' commands: 1400..1600 m/s [WorkHorse
#: "EC - Speed of Sound"; Pathfinder DVL Guide, PD5 "Speed of Sound"]
SOUND_SPEED_RANGE_MPS = (1400.0, 1600.0)
#: how far below the slowest sound possible at the ensemble's own temperature and
#: salinity (the surface value: sound speeds up with depth) the DVL's sound speed may be
#: before it is flagged (temperature sensors read a few tenths, not several degrees, off)
SOUND_SPEED_TOLERANCE_MPS = 15.0


def min_sound_speed_mps(temperature_c: float, salinity_ppt: float) -> float:
    """The slowest sound seawater of that temperature and salinity carries (m/s): its
    speed at the surface, :func:`drivers.seawater.sound_speed_mps` (Mackenzie 1981)."""
    return sound_speed_mps(temperature_c, salinity_ppt, 0.0)


_SOS_MIN, _SOS_MAX = SOUND_SPEED_RANGE_MPS


@lru_cache(maxsize=512)
def _too_slow(c: float, t: float, s: float) -> bool:
    """Whether sound speed ``c`` is more than :data:`SOUND_SPEED_TOLERANCE_MPS` slower
    than any water of temperature ``t`` and salinity ``s`` carries (only judged inside
    the equation's 2..30 degC, 25..40 ppt)."""
    if not (2.0 <= t <= 30.0 and 25.0 <= s <= 40.0):
        return False
    return c < min_sound_speed_mps(t, s) - SOUND_SPEED_TOLERANCE_MPS


@lru_cache(maxsize=64)
def _offsets_struct(n: int) -> struct.Struct:
    return struct.Struct(f"<{n}H")


@lru_cache(maxsize=64)
def _i16_struct(n: int) -> struct.Struct:
    return struct.Struct(f"<{n}h")


@lru_cache(maxsize=64)
def _u16_struct(n: int) -> struct.Struct:
    return struct.Struct(f"<{n}H")


def checksum(data: bytes | bytearray | memoryview) -> int:
    """PD0 checksum of ``data`` (the ensemble's first ``nbytes`` bytes): byte sum mod 65536."""
    return _byte_sum(data, 0, len(data)) & 0xFFFF


#: 65521 (Adler-32's modulus) is 241 mod 255; its inverse mod 255, for :func:`_byte_sum`
_INV_241 = pow(65521 % 255, -1, 255)


def _byte_sum(data: bytes | bytearray | memoryview, start: int, n: int) -> int:
    """The sum S of ``n`` bytes of ``data`` from ``start``, from two remainders computed in
    C: Adler-32's first half is ``(1 + S) mod 65521`` (RFC 1950, section 8.2) and the bytes
    read as one integer are ``S mod 255`` (256 = 1 mod 255); the Chinese remainder theorem
    gives S exactly while S < 65521 * 255, true for up to 65,520 bytes (longer spans are
    summed byte by byte). About 3x ``sum()`` of a slice at an ensemble's size."""
    view = data if start == 0 and n == len(data) else memoryview(data)[start : start + n]
    if n > 65520:
        return sum(view)
    a = (zlib.adler32(view) & 0xFFFF) - 1  # S mod 65521 (-1 when S = 65520 mod 65521)
    if a < 0:
        a += 65521
    k = ((int.from_bytes(view, "little") % 255 - a) * _INV_241) % 255
    return a + 65521 * k


# --------------------------------------------------------------------------- time


@lru_cache(maxsize=256)
def _day_epoch(year: int, month: int, day: int) -> int:
    """UNIX seconds at 00:00 UTC of a date (ValueError on an impossible date)."""
    return (date(year, month, day).toordinal() - 719163) * 86400


def _rtc_unix(
    year: int, month: int, day: int, hour: int, minute: int, sec: int, cs: int
) -> float | None:
    """RTC fields -> UNIX seconds (the RTC read as UTC), None when the RTC is impossible."""
    if not (1970 <= year <= 2099 and hour < 24 and minute < 60 and sec < 60 and cs < 100):
        return None
    try:
        base = _day_epoch(year, month, day)
    except ValueError:
        return None
    return base + hour * 3600 + minute * 60 + sec + cs / 100


# --------------------------------------------------------------------------- decoder


class _FixedLeader:
    """What the decoder keeps from one fixed leader (cached while its bytes repeat):
    ``ensemble_fields``, the DvlEnsemble values it gives (``_FL_TO_ENSEMBLE`` order), and
    what the velocity sections need."""

    __slots__ = (
        "beam_angle",
        "bin1_m",
        "cell_m",
        "convex",
        "ensemble_fields",
        "frame_index",
        "manual_sound_speed",
        "nbeams",
        "ncells",
        "raw",
        "three_beam",
        "tilts",
    )

    def __init__(self, raw: bytes) -> None:
        self.raw = raw
        n = len(raw)
        f = FIXED_LEADER.decode(raw, 0, n)
        config = f["system_config"]
        ex = f["coordinate_transform"]
        self.convex = bool(config & _CONVEX_BIT)
        self.nbeams = f["num_beams"]
        self.ncells = f["num_cells"]
        self.cell_m = f["cell_size_m"]
        self.frame_index = (ex >> 3) & 3
        self.three_beam = bool(ex & _EX_3BEAM)
        self.tilts = bool(ex & _EX_TILTS)
        # EZ bits 7:6: 0 = the EC (manual) sound speed, 1 = calculated, 3 = a sensor's
        self.manual_sound_speed = f["sensor_source"] >> 6 == 0
        self.bin1_m = f["bin1_distance_m"] if n >= _FL_HAS_BIN1 else None
        angle: float | None = None
        if n >= _FL_HAS_BEAM_ANGLE and f["beam_angle_deg"]:
            angle = f["beam_angle_deg"]
        else:
            angle = _CONFIG_BEAM_ANGLE.get((config >> 8) & 3)
        self.beam_angle = angle
        derived = {
            "firmware": f"{f['firmware_version']}.{f['firmware_revision']:02d}",
            "beam_angle_deg": angle,
            "convex": self.convex,
            "cell_size_m": self.cell_m,
            "num_cells": self.ncells,
            "bin1_distance_m": self.bin1_m,
            "blank_m": f["blank_m"],
            "num_beams": self.nbeams,
            "heading_alignment_deg": f["heading_alignment_cdeg"] / 100.0,
            "heading_bias_deg": f["heading_bias_cdeg"] / 100.0,
            "heading_from_sensor": bool(f["sensor_source"] & _EZ_HEADING),
        }
        self.ensemble_fields = tuple(derived[name] for name in _FL_TO_ENSEMBLE)


class Pd0Decoder(Decoder):
    """Streaming PD0 decoder.

    Options: ``latency_s`` (for the rx clock); ``clock``: ``"sensor"`` (default,
    ``t_valid`` = the variable leader's RTC read as UTC, plus ``rtc_offset_s``; the Y2K RTC
    at offset 57 when the section has >= 65 bytes) or ``"rx"`` (``t_rx - latency_s``); an
    impossible RTC falls back to rx and is counted (``pd0.rtc_invalid``);
    ``rtc_offset_s`` (default 0, any finite number): seconds added to the ADCP's RTC to get
    UTC, for an RTC set to local time (WinRiver files often are: winriver02.PD0 needs
    +14426.3 s, UTC-4 and 26 s slow); ``DvlEnsemble.rtc_unix`` stays the RTC as read.
    ``max_ensemble_bytes``: the largest ``nbytes`` accepted (default
    :data:`DEFAULT_MAX_ENSEMBLE_BYTES`), which also bounds how long a false sync can make
    the decoder wait.

    Embedded NMEA (WinRiver II, :data:`~drivers.rdi_pd0_layout.WINRIVER_NMEA` and the text
    blocks 0x2100-0x2104): each sentence becomes the GNSS message :mod:`drivers.nmea` makes
    of it (GnssFix, GnssVelocity, Heading, ...) after the ensemble's own messages, with
    the ensemble's ``t_rx``. A GGA's time of day is dated on the day that puts it nearest
    the ensemble's time (RTC + ``rtc_offset_s``, minus the block's delta time where it has
    one; ``t_rx - latency_s`` when the RTC is impossible): right while the RTC is within
    12 h of UTC, so an RTC in a UTC+12..+14 zone needs ``rtc_offset_s``. Sentences without
    a time (VTG, HDT) get that ensemble time. A sentence repeating one already decoded in
    the same ensemble (WinRiver copies one of its 0x2022 GGAs into 0x2101) is dropped.

    Sound speed (the variable leader's, which the DVL scaled its velocities with): outside
    :data:`SOUND_SPEED_RANGE_MPS` (the EC command's range) it is reported as None and
    counted ``pd0.sound_speed_invalid`` (and in ``invalid_values``). A manual one (EZ:
    "use EC") more than :data:`SOUND_SPEED_TOLERANCE_MPS` below the slowest sound the
    ensemble's own temperature and salinity allow (:func:`min_sound_speed_mps`: the
    surface value, Mackenzie 1981) is kept, as the speed the velocities were computed with
    (a consumer can rescale them), and counted ``pd0.sound_speed_inconsistent``
    (whoi-rdi-pd0-badsoundspeed.bin: EC1500 at 27.2 degC, 35 ppt, where sound runs at
    >= 1539 m/s); one the DVL calculated or measured is not judged.

    Stats reasons: ``pd0.7f79`` (skipped 7F79 records), ``pd0.unknown_id:0xNNNN``,
    ``pd0.bad_nbytes``, ``pd0.no_data_types`` (a header with N = 0), ``pd0.bad_offsets``,
    ``pd0.sound_speed_invalid``, ``pd0.sound_speed_inconsistent``, ``pd0.rtc_invalid``,
    ``pd0.no_fixed_leader``,
    ``pd0.bt_short``, ``pd0.no_bottom_lock`` (a bottom track without a velocity: out of
    range; not in ``invalid_values``: the DVL reports a state, not a bad value),
    ``pd0.profile_beams``; Pioneer sections:
    ``pd0.bt_high_res_short`` / ``pd0.bt_range_short`` (too short for their fields: 0x0600's
    values are used), ``pd0.bt_high_res_without_bt`` (no 0x0600 to go with them); embedded
    NMEA, all counted, none an error of the stream: ``pd0.nmea.repeat``,
    ``pd0.nmea.no_sentence`` (an empty placeholder), ``pd0.nmea.invalid:<where>`` (a
    block whose content is not a sentence, also in ``invalid_values``: winriver02.PD0 has
    1,500 such stale 0x2022 blocks), ``pd0.nmea.winriver_id:<n>`` (a block form navd does
    not read), and :class:`~drivers.nmea.NmeaDecoder`'s own reasons prefixed ``pd0.nmea.``
    (``unsupported:DBT``, ...).
    """

    name: ClassVar[str] = "rdi_pd0"
    #: nbytes is a u16, so no ensemble exceeds 65535 + 2 bytes; the configured
    #: ``max_ensemble_bytes`` is enforced by the framer itself (see _decode).
    max_frame: ClassVar[int] = 65537

    def __init__(
        self,
        latency_s: float = 0.0,
        clock: str = "sensor",
        max_ensemble_bytes: int = DEFAULT_MAX_ENSEMBLE_BYTES,
        rtc_offset_s: float = 0.0,
    ) -> None:
        super().__init__(latency_s=latency_s)
        if clock not in ("sensor", "rx"):
            raise ValueError(f"clock must be 'sensor' or 'rx', got {clock!r}")
        if not 8 <= int(max_ensemble_bytes) <= 65535:
            raise ValueError(f"max_ensemble_bytes must be in 8..65535, got {max_ensemble_bytes!r}")
        if (
            isinstance(rtc_offset_s, bool)
            or not isinstance(rtc_offset_s, (int, float))
            or not math.isfinite(rtc_offset_s)
        ):
            raise ValueError(f"rtc_offset_s must be a finite number (s), got {rtc_offset_s!r}")
        self.clock = clock
        self.max_ensemble_bytes = int(max_ensemble_bytes)
        self.rtc_offset_s = float(rtc_offset_s)
        self._fl: _FixedLeader | None = None
        self._gnss: EmbeddedNmea | None = None  # made for the first NMEA block
        #: offset table -> (nbytes, getter of the section IDs' bytes, those bytes, where
        #: each section is): the layout, judged once while the instrument keeps it
        self._plans: dict[tuple[int, ...], tuple[Any, ...]] = {}

    # -- framing ---------------------------------------------------------------------

    def _decode(self) -> list[Message]:
        buf = self.buf
        data = buf.data
        n = len(data)
        stats = self.stats
        maxnb = self.max_ensemble_bytes
        out: list[Message] = []
        pos = 0  # everything before pos is used or discarded
        used = 0  # bytes of pos that were valid records
        need = 0  # bytes the record at pos needs before it can be judged
        find = data.find
        plans = self._plans
        while True:
            i = find(0x7F, pos)
            if i < 0:
                pos = n
                break
            if i + 6 > n:
                pos = i  # maybe a header: wait for more
                need = 6
                break
            src = data[i + 1]
            if src != 0x7F and src != 0x79:
                pos = i + 1
                continue
            nb = data[i + 2] | (data[i + 3] << 8)
            nt = data[i + 5]
            hdr = 6 + 2 * nt
            if nt == 0 or nb < hdr + 2 or nb > maxnb:
                stats.length_errors += 1
                stats.count("pd0.no_data_types" if nt == 0 else "pd0.bad_nbytes")
                pos = i + 1
                continue
            if i + hdr > n:
                pos = i
                need = hdr
                break
            offs = _offsets_struct(nt).unpack_from(data, i + 6)
            plan = plans.get(offs)
            if plan is None or plan[0] != nb:  # a table not seen with this nbytes: check it
                prev = hdr - 2
                ok = True
                for o in offs:
                    if o < prev + 2:
                        ok = False
                        break
                    prev = o
            else:  # the same table and nbytes as an ensemble the plan came from: valid
                ok, prev = True, offs[-1]
            if not ok or prev + 2 > nb:
                stats.length_errors += 1
                stats.count("pd0.bad_offsets")
                pos = i + 1
                continue
            end = i + nb
            if end + 2 > n:
                pos = i
                need = nb + 2
                break
            seg = data[i:end]  # the ensemble on its own: offsets from its first byte
            if (_byte_sum(seg, 0, nb) & 0xFFFF) != (data[end] | (data[end + 1] << 8)):
                stats.checksum_errors += 1
                pos = i + 1
                continue
            # a checksum-valid record
            pos = end + 2
            used += nb + 2
            if src == 0x79:
                stats.count("pd0.7f79")
                continue
            stats.frames += 1
            try:
                self._ensemble(seg, nb, offs, buf.t_at(i), out)
            except Exception as exc:  # never the stream's fault: count and go on
                stats.parse_errors += 1
                stats.count(f"pd0.internal:{type(exc).__name__}")
        stats.discarded_bytes += pos - used
        buf.consume(pos)
        buf.need = need
        return out

    # -- one ensemble ----------------------------------------------------------------

    def _ensemble(
        self,
        data: bytearray,
        nb: int,
        offs: tuple[int, ...],
        t_rx: float,
        out: list[Message],
    ) -> None:
        """One checksum-valid ensemble, ``data`` holding it from byte 0 (``offs``: its
        offset table)."""
        stats = self.stats
        gnss: list[tuple[int, int, int]] | None = None  # WinRiver NMEA blocks
        plan = self._plans.get(offs)
        if plan is not None and plan[0] == nb and plan[1](data) == plan[2]:
            # the layout of the ensemble before (the same section IDs at the same offsets)
            fl_at, fl_len, vl, vl_len, bt, bt_len, vel, vel_len, hr, hr_len, br, br_len = plan[3]
            if fl_at >= 0:
                fl = self._fl
                if fl is None or fl.raw != data[fl_at : fl_at + fl_len]:
                    self._fl = _FixedLeader(bytes(data[fl_at : fl_at + fl_len]))
        else:
            vl, vl_len, bt, bt_len, vel, vel_len, hr, hr_len, br, br_len, gnss = self._sections(
                data, nb, offs
            )
        fl = self._fl
        if fl is None:
            stats.count("pd0.no_fixed_leader")

        # variable leader [VARIABLE_LEADER]
        ens: int | None = None
        rtc: float | None = None
        bit: int | None = None
        leader: tuple[Any, ...] = _NO_VL  # its DvlEnsemble values, heading_deg .. pressure_dbar
        if vl >= 0 and vl_len >= VL_REQUIRED:
            if vl_len >= _VL_SIZE:
                r = _VL_UNPACK(data, vl)
            else:
                r = _VL_READ.unpack(data, vl, vl_len)
            ens = r[_VL_ENS_LSB] | (r[_VL_ENS_MSB] << 16)
            if vl_len >= _VL_HAS_Y2K:  # prefer the Y2K RTC; fall back to the 2-digit one
                cc, yy, mo, dd, hh, mi, ss, cs = r[_VL_RTC_Y2K]
                rtc = _rtc_unix(cc * 100 + yy, mo, dd, hh, mi, ss, cs)
            if rtc is None:
                yy, mo, dd, hh, mi, ss, cs = r[_VL_RTC]
                rtc = _rtc_unix(2000 + yy if yy < 70 else 1900 + yy, mo, dd, hh, mi, ss, cs)
            bit = r[_VL_BIT]
            leader = _VL_TO_ENSEMBLE(r)
            if vl_len < _VL_HAS_PRESSURE:  # an older variable leader: no pressure
                k = _PRESSURE_IN_LEADER
                leader = (*leader[:k], None, *leader[k + 1 :])
            c = leader[_SOS_AT]
            if not _SOS_MIN <= c <= _SOS_MAX:  # not a speed of sound EC can set: None
                stats.invalid_values += 1
                stats.count("pd0.sound_speed_invalid")
                leader = (*leader[:_SOS_AT], None, *leader[_SOS_AT + 1 :])
            elif (
                fl is not None
                and fl.manual_sound_speed
                and _too_slow(c, leader[_TEMP_AT], leader[_SAL_AT])
            ):  # kept, flagged
                stats.count("pd0.sound_speed_inconsistent")
        elif vl >= 0:
            stats.parse_errors += 1
            stats.count("pd0.vl_short")
        if self.clock == "sensor" and rtc is not None:
            t_valid = rtc + self.rtc_offset_s
        else:
            if self.clock == "sensor":
                stats.count("pd0.rtc_invalid")
            t_valid = t_rx - self.latency_s

        if fl is not None:
            frame, fixed = FRAMES[fl.frame_index], fl.ensemble_fields
            out.append(_make_ensemble(t_rx, t_valid, ens, frame, leader, rtc, bit, fixed))
        else:
            out.append(_make_ensemble(t_rx, t_valid, ens, None, leader, rtc, bit, _NO_FL))

        if bt >= 0:
            hires = None if hr < 0 and br < 0 else (hr, hr_len, br, br_len)
            self._bottom_track(data, bt, bt_len, hires, t_rx, t_valid, ens, out)
        elif hr >= 0 or br >= 0:
            stats.count("pd0.bt_high_res_without_bt")
        if vel >= 0:  # the water profile: i16 mm/s per cell and beam
            if fl is not None and fl.nbeams != 4:
                stats.count("pd0.profile_beams")
            else:
                ncells = (vel_len - 2) // 8
                if fl is not None and fl.ncells < ncells:
                    ncells = fl.ncells
                raw = _u16_struct(4 * ncells).unpack_from(data, vel + 2)
                it = map(mps_table().__getitem__, raw)
                cells: tuple[OptVec4, ...] = tuple(zip(it, it, it, it, strict=True))
                if fl is None:
                    out.append(_new_profile(t_rx, t_valid, ens, "beam", 0.0, 0.0, cells))
                else:
                    frame = FRAMES[fl.frame_index]
                    bin1 = fl.bin1_m or 0.0
                    out.append(_new_profile(t_rx, t_valid, ens, frame, fl.cell_m, bin1, cells))
        if gnss is not None:
            near = t_rx - self.latency_s if rtc is None else rtc + self.rtc_offset_s
            if self._gnss is None:
                self._gnss = EmbeddedNmea()
            self._gnss.decode(stats, data, gnss, t_rx, near, out)

    def _sections(self, data: bytearray, nb: int, offs: tuple[int, ...]) -> tuple[Any, ...]:
        """Where each section the decoder reads starts and how long it is (-1, 0 if
        absent), the WinRiver NMEA blocks (None if none); takes the fixed leader and
        counts unknown IDs. A layout without NMEA blocks, unknown IDs or a short fixed
        leader is kept as the plan for the next ensemble with the same offset table."""
        stats = self.stats
        vl = bt = vel = hr = br = fl_at = -1
        vl_len = bt_len = vel_len = hr_len = br_len = fl_len = 0
        gnss: list[tuple[int, int, int]] | None = None
        plain = True
        last = len(offs) - 1
        for k, start in enumerate(offs):
            sid = data[start] | (data[start + 1] << 8)
            length = (offs[k + 1] if k < last else nb) - start
            if sid == _FL:
                fl = self._fl
                if fl is None or fl.raw != data[start : start + length]:
                    if length < 10:
                        stats.parse_errors += 1
                        stats.count("pd0.fl_short")
                        plain = False
                        continue
                    self._fl = _FixedLeader(bytes(data[start : start + length]))
                fl_at, fl_len = start, length
            elif sid == _VL:
                vl, vl_len = start, length
            elif sid == _BT:
                bt, bt_len = start, length
            elif sid == _VEL:
                vel, vel_len = start, length
            elif sid == _BT_HR:
                hr, hr_len = start, length
            elif sid == _BT_RNG:
                br, br_len = start, length
            elif sid == _WR_NMEA or sid in WINRIVER_TEXT_IDS:
                if gnss is None:
                    gnss = []
                gnss.append((sid, start, length))
            elif sid not in SECTION_IDS:
                stats.unknown_records += 1
                stats.count(f"pd0.unknown_id:0x{sid:04X}")
                plain = False
        if plain and gnss is None:
            if len(self._plans) >= 16:
                self._plans.clear()
            ids = [p for o in offs for p in (o, o + 1)]
            get = operator.itemgetter(*ids)
            where = (fl_at, fl_len, vl, vl_len, bt, bt_len, vel, vel_len, hr, hr_len, br, br_len)
            self._plans[offs] = (nb, get, get(data), where)
        return vl, vl_len, bt, bt_len, vel, vel_len, hr, hr_len, br, br_len, gnss

    def _bottom_track(
        self,
        data: bytearray,
        bt: int,
        bt_len: int,
        hires: tuple[int, int, int, int] | None,
        t_rx: float,
        t_valid: float,
        ens: int | None,
        out: list[Message],
    ) -> None:
        """The bottom-track section at ``bt`` [BOTTOM_TRACK]: its reference layer's water
        velocity, then the bottom track (from 0x5803 / 0x5804 when the ensemble has them:
        ``hires`` = their start and length, -1 for one it has not)."""
        stats = self.stats
        fl = self._fl
        if fl is None:
            stats.count("pd0.bt_no_fixed_leader")
            return
        if bt_len < BT_REQUIRED:
            stats.parse_errors += 1
            stats.count("pd0.bt_short")
            return
        if bt_len >= _BT_SIZE:
            r = _BT_UNPACK(data, bt)
        else:  # an older bottom track: zero-padded, so no MSBs, no reference layer
            r = _BT_READ.unpack(data, bt, bt_len)
        rng = r[_BT_RANGE_LSB]
        m1, m2, m3, m4 = r[_BT_RANGE_MSB]
        if m1 or m2 or m3 or m4:
            rng = (
                rng[0] + (m1 << 16),
                rng[1] + (m2 << 16),
                rng[2] + (m3 << 16),
                rng[3] + (m4 << 16),
            )
        _, ref_near, ref_far = r[_BT_REF_LAYER]
        if ref_far > ref_near and (ref_vel := r[_BT_REF_VEL]) != _ALL_INVALID:
            out.append(
                bottom_track_from_wire(
                    t_rx, t_valid, fl.frame_index, ref_vel, (0, 0, 0, 0), fl.beam_angle,
                    fl.convex, fl.three_beam, ens, r[_BT_REF_CORR], r[_BT_REF_INT],
                    r[_BT_REF_PG], kind="water", level=fl.tilts,
                )
            )  # fmt: skip
        reported = ranges = None  # Pioneer / Tasman: the high-resolution sections win
        if hires is not None:
            reported, ranges = self._high_res(data, *hires)
        msg = bottom_track_message(
            t_rx, t_valid, fl.frame_index,
            wire_slots(r[_BT_VEL]) if reported is None else reported,
            wire_ranges(rng) if ranges is None else ranges,
            fl.beam_angle, fl.convex, fl.three_beam, ens, r[_BT_CORR], r[_BT_AMP],
            r[_BT_PG], "bottom", fl.tilts,
        )  # fmt: skip
        if msg.vel_mps is None:  # no bottom lock (out of range): the DVL's state, no error
            stats.count("pd0.no_bottom_lock")
        out.append(msg)

    def _high_res(
        self, data: bytearray, hr: int, hr_len: int, br: int, br_len: int
    ) -> tuple[OptVec4 | None, OptVec4 | None]:
        """The bottom track's slots (m/s, 0x0600's sign) from 0x5803 and beam ranges (m)
        from 0x5804, each None where its section is absent or too short (counted)."""
        reported: OptVec4 | None = None
        ranges: OptVec4 | None = None
        if hr >= 0 and hr_len >= _HR_NEEDS:
            # [BT_HIGH_RES] the section's sign is the instrument's motion: negated into
            # 0x0600's "bottom moving" slots (see the layout's note)
            b1, b2, b3, b4 = _HR_BT_VEL(BT_HIGH_RES.unpack(data, hr, hr_len))[0]
            reported = (
                None if b1 is None else -b1,
                None if b2 is None else -b2,
                None if b3 is None else -b3,
                None if b4 is None else -b4,
            )
        elif hr >= 0:
            self.stats.parse_errors += 1
            self.stats.count("pd0.bt_high_res_short")
        if br >= 0 and br_len >= _BR_NEEDS:
            ranges = _BR_BEAM_RANGE(BT_RANGE.unpack(data, br, br_len))[0]  # [BT_RANGE]
        elif br >= 0:
            self.stats.parse_errors += 1
            self.stats.count("pd0.bt_range_short")
        return reported, ranges


# --------------------------------------------------------------------------- encoder


def _pack(st: struct.Struct, *values: object) -> bytes:
    try:
        return st.pack(*values)
    except struct.error as exc:
        raise ValueError(f"PD0 field out of range: {exc}") from None


def _q(x: float | None, scale: float, default: int = 0) -> int:
    """Quantise a value to its wire integer (``round(x * scale)``), None -> default."""
    return default if x is None else round(x * scale)


def _vel_i16(v: float | None) -> int:
    return INVALID_VEL if v is None else round(v * 1000)


def _rtc_fields(t: float) -> tuple[int, int, int, int, int, int, int, int]:
    """UNIX seconds -> (century, year%100, month, day, hour, minute, second, hundredths)."""
    total_cs = round(t * 100)
    secs, cs = divmod(total_cs, 100)
    d = datetime.fromtimestamp(secs, UTC)
    return d.year // 100, d.year % 100, d.month, d.day, d.hour, d.minute, d.second, cs


def _fixed_leader(
    ens: DvlEnsemble, ncells: int, cell_m: float, bin1_m: float, ex_flags: int
) -> bytes:
    fw = ens.firmware or "51.41"
    try:
        ver_s, rev_s = fw.split(".")
        ver, rev = int(ver_s), int(rev_s)
    except ValueError:
        raise ValueError(f"firmware must look like '51.41', got {fw!r}") from None
    angle = 20.0 if ens.beam_angle_deg is None else ens.beam_angle_deg
    convex = True if ens.convex is None else ens.convex
    # LSB: 600 kHz (0b011), convex bit 3, transducer attached (bit 6), down-looking
    # MSB: beam-angle bits 1:0, 4-beam Janus (0b0100 in bits 7:4)
    lsb = 0x43 | (_CONVEX_BIT if convex else 0)
    msb = 0x40 | _BEAM_ANGLE_CONFIG.get(float(angle), 3)
    frame = ens.coordinate_frame or "earth"
    if frame not in FRAME_INDEX:
        raise ValueError(f"coordinate_frame must be one of {FRAMES}, got {frame!r}")
    ex = (FRAME_INDEX[frame] << 3) | (ex_flags & 0x07)
    return FIXED_LEADER.encode(
        {
            "firmware_version": ver,
            "firmware_revision": rev,
            "system_config": lsb | (msb << 8),
            "num_beams": ens.num_beams,
            "num_cells": ncells,
            "cell_size_m": cell_m,
            "blank_m": ens.blank_m,
            "coordinate_transform": ex,
            "heading_alignment_cdeg": round(100 * (ens.heading_alignment_deg or 0.0)),
            "heading_bias_cdeg": round(100 * (ens.heading_bias_deg or 0.0)),
            "sensor_source": 0x7D if ens.heading_from_sensor is not False else 0x6D,
            "bin1_distance_m": bin1_m,
            "beam_angle_deg": angle,
        }
    )


def _variable_leader(ens: DvlEnsemble) -> bytes:
    n = 0 if ens.ensemble_number is None else ens.ensemble_number
    if not 0 <= n < 1 << 24:
        raise ValueError(f"ensemble_number must be in 0..2**24-1, got {n}")
    t = ens.rtc_unix if ens.rtc_unix is not None else ens.t_valid
    cc, yy, mo, dd, hh, mi, ss, cs = _rtc_fields(t)
    values = {name: getattr(ens, name) for name in _ENSEMBLE_FIELDS[4:12]}
    return VARIABLE_LEADER.encode(
        {
            **values,
            "ensemble_lsb": n & 0xFFFF,
            "ensemble_msb": n >> 16,
            "bit_result": ens.bit_result,
            **dict(zip(_RTC_FIELDS, (yy, mo, dd, hh, mi, ss, cs), strict=True)),
            **dict(zip(_Y2K_FIELDS, (cc, yy, mo, dd, hh, mi, ss, cs), strict=True)),
        }
    )


_RTC_FIELDS = tuple(f"rtc_{p}" for p in ("year", "month", "day", "hour", "minute", "second"))
_RTC_FIELDS += ("rtc_hundredths",)
_Y2K_FIELDS = ("rtc_y2k_century", *(n.replace("rtc_", "rtc_y2k_") for n in _RTC_FIELDS))


def _bottom_track(
    bt: DvlVelocity, water: DvlVelocity | None = None, lenient: bool = False
) -> bytes:
    """The 0x0600 section of ``bt`` (with ``water`` in its reference layer). ``lenient``:
    slots and ranges that do not fit 0x0600 are written invalid (-32768 / 0), not refused
    (the high-resolution sections carry them)."""
    rng = bt.range_m or (None, None, None, None)
    rcm = [_q(r, 100) for r in rng]
    slots = [_vel_i16(v) for v in bt.reported_mps]
    if lenient:
        rcm = [r if 0 <= r < 1 << 24 else 0 for r in rcm]
        slots = [v if -32768 <= v <= 32767 else INVALID_VEL for v in slots]
    if any(not 0 <= r < 1 << 24 for r in rcm):
        raise ValueError(f"BT range out of 0..167772.15 m: {rng!r}")
    values: dict[str, Any] = {
        "range_lsb_cm": [r & 0xFFFF for r in rcm],
        "range_msb": [r >> 16 for r in rcm],
        "velocity_mmps": slots,
        "correlation": bt.correlation,
        "eval_amplitude": bt.eval_amplitude,
        "percent_good": bt.percent_good,
    }
    if water is not None:  # else the reference layer stays all zeros
        values["ref_layer_dm"] = REF_LAYER_DM
        values["ref_velocity_mmps"] = [_vel_i16(v) for v in water.reported_mps]
        values["ref_correlation"] = water.correlation
        values["ref_intensity"] = water.eval_amplitude
        values["ref_percent_good"] = water.percent_good
    return BOTTOM_TRACK.encode(values)


def _needs_high_res(bt: DvlVelocity) -> bool:
    """Whether ``bt`` has a slot off the mm/s grid or a range off the cm grid."""
    return any(v is not None and round(v * 1000) / 1000 != v for v in bt.reported_mps) or any(
        r is not None and round(r * 100) / 100 != r for r in bt.range_m or ()
    )


def _high_res_sections(bt: DvlVelocity, sound_speed_mps: float | None) -> list[bytes]:
    """0x5803 and 0x5804 for ``bt`` (0x5803 in the sign the capture shows: negated)."""
    velocity = bt.reported_mps
    return [
        BT_HIGH_RES.encode(
            {
                "bt_velocity_mps": [None if v is None else -v for v in velocity],
                "sound_speed_mps": 1500.0 if sound_speed_mps is None else sound_speed_mps,
            }
        ),
        BT_RANGE.encode({"beam_range_m": bt.range_m}),
    ]


def _velocity(profile: DvlWaterProfile) -> bytes:
    flat = [_vel_i16(v) for cell in profile.velocity_mps for v in cell]
    return _U16.pack(_VEL) + _pack(_i16_struct(len(flat)), *flat)


def encode_ensemble(
    ensemble: DvlEnsemble,
    bt: DvlVelocity | None = None,
    profile: DvlWaterProfile | None = None,
    *,
    water: DvlVelocity | None = None,
    ex_flags: int = 0x07,
    high_res: bool = False,
    gnss: Sequence[Message] = (),
    extra_sections: Sequence[bytes] = (),
) -> bytes:
    """One complete PD0 ensemble: header, offset table, fixed leader (59 bytes), variable
    leader (65 bytes), optional velocity (0x0100), optional bottom track (0x0600, 85
    bytes) with, for a Pioneer-style ensemble, the high-resolution velocity (0x5803, 70
    bytes) and range (0x5804, 41 bytes) sections, 2 reserved bytes and the checksum.

    - Leaders come from ``ensemble``: frame (``coordinate_frame``, default "earth"),
      firmware, beam angle (default 20°), convex (default True), cell size, number of
      cells, bin-1 distance, blank, ensemble number (None -> 0), heading/pitch/roll,
      temperature, depth, sound speed (None -> 1500), salinity (None -> 35), pressure,
      BIT. The RTC (both the 2-digit one and the Y2K one) is ``ensemble.rtc_unix``, or
      ``ensemble.t_valid`` when that is None, rounded to 0.01 s.
    - ``bt``: its ``reported_mps`` (wire slots, m/s, None -> -32768), ``range_m`` (None ->
      0), correlation / eval amplitude / percent good (None -> 0). ``vel_mps`` is not
      read: build ``bt`` with :func:`make_bottom_track` to get consistent values.
    - ``water``: a water-track velocity (``kind="water"``, its ``reported_mps`` and
      quality fields) written into the bottom-track section's reference layer
      (:data:`REF_LAYER_DM`); without ``bt`` an invalid bottom track carries it.
    - ``profile``: the per-cell slots; its cell count sets the fixed leader's number of
      cells (``ensemble.num_cells`` must agree when given); cell size and bin-1 distance
      come from ``ensemble`` when set, else from ``profile``.
    - ``high_res``: also write 0x5803 and 0x5804 with ``bt`` (a Pioneer / Tasman
      ensemble: its slots at 0.01 mm/s, its ranges at 0.1 mm; 0x0600 then carries them
      rounded to mm/s and cm, -32768 / 0 where they do not fit), as
      :func:`make_bottom_track` with ``high_res=True`` or a decoded Pioneer ensemble gives
      them. The distances made good, the water-mass slots and 0x5804's slant / vertical
      ranges are written as "none" (navd does not read them); 0x5803's speed of sound is
      ``ensemble.sound_speed_mps`` (None -> 1500).
    - ``gnss``: GNSS messages (GGA GnssFix, VTG GnssVelocity, HDT Heading) written after
      the bottom track as WinRiver II 0x2022 blocks with a delta time of 0
      (:func:`drivers.rdi_pd0_nmea.winriver_section`; text blocks go in
      ``extra_sections``, :func:`drivers.rdi_pd0_nmea.nmea_text_section`).
    - ``ex_flags``: EX bits 2:0 (tilts, 3-beam solutions, bin mapping); ``extra_sections``:
      raw sections (each starting with its own ID) appended to the offset table, e.g. to
      test unknown IDs.

    Values are quantised to the wire's resolution; a value that does not fit its field
    raises ValueError.
    """
    cell_m = ensemble.cell_size_m
    bin1_m = ensemble.bin1_distance_m
    ncells = ensemble.num_cells
    if profile is not None:
        if ncells is not None and ncells != len(profile.velocity_mps):
            raise ValueError(
                f"ensemble.num_cells={ncells} but the profile has {len(profile.velocity_mps)}"
            )
        ncells = len(profile.velocity_mps)
        cell_m = profile.cell_size_m if cell_m is None else cell_m
        bin1_m = profile.bin1_distance_m if bin1_m is None else bin1_m
    v = bt if bt is not None else water
    if v is not None and v.coordinate_frame == "ship":  # levelled or not: EX's tilts bit
        ex_flags = ex_flags | _EX_TILTS if v.vel_frame == SHIP_LEVEL else ex_flags & ~_EX_TILTS
    sections = [
        _fixed_leader(
            ensemble,
            0 if ncells is None else ncells,
            1.0 if cell_m is None else cell_m,
            2.09 if bin1_m is None else bin1_m,
            ex_flags,
        ),
        _variable_leader(ensemble),
    ]
    if profile is not None:
        sections.append(_velocity(profile))
    if water is not None and bt is None:
        bt = make_bottom_track(
            water.t_rx, water.t_valid, None, water.coordinate_frame, None,
            ensemble_number=water.ensemble_number, eval_amplitude=(0, 0, 0, 0),
            level=water.vel_frame == SHIP_LEVEL,
        )
    if bt is not None:
        sections.append(_bottom_track(bt, water, lenient=high_res))
        if high_res:
            sections += _high_res_sections(bt, ensemble.sound_speed_mps)
    sections.extend(winriver_section(m) for m in gnss)
    sections.extend(bytes(s) for s in extra_sections)
    return frame_sections(sections)


def frame_sections(sections: Sequence[bytes], sync: int = 0x7F, reserved: bytes = b"\0\0") -> bytes:
    """Wrap raw sections (each starting with its u16 ID) in a PD0 record: header
    ``7F <sync> nbytes 00 N``, offset table, the sections, ``reserved`` (the 2 bytes real
    ensembles carry before the checksum) and the checksum. ``sync=0x79`` makes a 7F79
    record. Used by :func:`encode_ensemble`, and by tests to build odd layouts."""
    offsets = []
    o = 6 + 2 * len(sections)
    for sec in sections:
        offsets.append(o)
        o += len(sec)
    nbytes = o + len(reserved)
    if nbytes > 65535:
        raise ValueError(f"record of {nbytes} bytes does not fit PD0's u16 length")
    body = b"".join(
        [
            _HDR.pack(0x7F, sync, nbytes, 0, len(sections)),
            _offsets_struct(len(sections)).pack(*offsets),
            *sections,
            reserved,
        ]
    )
    return body + _U16.pack(checksum(body))


def _default_ensemble(
    t_rx: float, t_valid: float, ensemble_number: int | None, frame: str
) -> DvlEnsemble:
    """The leaders around a velocity :func:`encode` was given alone: heading not from the
    DVL's own sensor (EZ), so an earth-frame velocity is on true north (the vehicle's
    gyro's heading, as on an ROV whose DVL takes it), not magnetic."""
    return DvlEnsemble(
        t_rx=t_rx,
        t_valid=t_valid,
        ensemble_number=ensemble_number,
        coordinate_frame=frame,
        heading_deg=0.0,
        pitch_deg=0.0,
        roll_deg=0.0,
        temperature_c=10.0,
        transducer_depth_m=0.0,
        sound_speed_mps=1500.0,
        salinity_ppt=35.0,
        pressure_dbar=0.0,
        rtc_unix=t_valid,
        heading_from_sensor=False,
    )


def encode(msg: Message) -> bytes:
    """A PD0 ensemble carrying ``msg``.

    - :class:`DvlEnsemble`: the leaders only.
    - :class:`DvlVelocity` (``kind="bottom"``): a default ensemble (20° convex head, frame
      ``msg.coordinate_frame``, RTC = ``msg.t_valid``, ensemble number from ``msg``)
      around its bottom track, with the Pioneer high-resolution sections when a slot or a
      range is off 0x0600's mm/s / cm grid; decoding gives a DvlEnsemble then ``msg`` back.
    - :class:`DvlVelocity` (``kind="water"``): the same around an invalid bottom track
      whose reference layer carries it; decoding gives the DvlEnsemble, ``msg``, then the
      invalid bottom track.
    - :class:`DvlWaterProfile`: a default ensemble with the profile (no bottom track).

    For full control use :func:`encode_ensemble`.
    """
    if isinstance(msg, DvlEnsemble):
        return encode_ensemble(msg)
    if isinstance(msg, DvlVelocity):
        ens = _default_ensemble(msg.t_rx, msg.t_valid, msg.ensemble_number, msg.coordinate_frame)
        if msg.kind == "water":
            return encode_ensemble(ens, water=msg)
        if msg.kind != "bottom":
            raise ValueError(f"PD0 carries bottom or water velocity, not kind={msg.kind!r}")
        return encode_ensemble(ens, bt=msg, high_res=_needs_high_res(msg))
    if isinstance(msg, DvlWaterProfile):
        ens = _default_ensemble(msg.t_rx, msg.t_valid, msg.ensemble_number, msg.coordinate_frame)
        return encode_ensemble(ens, profile=msg)
    raise ValueError(f"PD0 cannot encode {type(msg).__name__}")
