"""Format a navd :class:`~navd.solution.Solution` as NMEA 0183 sentences.

Layouts follow gpsd's "NMEA Revealed" (docs/protocols.md, NMEA); the field-by-field mapping, the
quality and HDOP conventions are documented in ``docs/nmea-output.md``. In short:

- GGA always (without a position too, unless ``no_fix_gga=False``); RMC, ZDA, HDT, VTG,
  GST on request (``sentences=``); the target sentences (``$PSIMSSB``, ``$PTSAG``,
  ``$PTSAQ``, TTM, TLL, ``!AIVDM``: :mod:`navd.outputs.survey`), with no GGA added.
  Displays and gpsd need RMC or ZDA to know the *date*: GGA alone carries only the time of
  day.
- Talker ``IN`` (integrated navigation) by default: a DVL/INS position is not a GNSS fix,
  and the talker says so. ``GP`` is available for displays that filter on it.
- Quality 6 ("estimated / dead reckoning") for every navd solution with a position;
  ``init``/``no_fix`` (or a missing position) give quality 0 and *empty* lat/lon fields.
- Unknown values are empty fields, never zeros. NaN and infinities count as unknown.
- Lat/lon minutes are rounded in integer units of the last decimal (the shared helpers
  ``drivers.nmea.deg_to_nmea_lat/lon``), so 59.9999996' carries into the degrees instead
  of printing ``60.00000``; longitude is wrapped into [-180, 180]; a latitude beyond +-90
  is no fix. The UTC time is rounded to
  centiseconds the same way, and the date is taken from the *rounded* time (23:59:59.996
  prints as 00:00:00.00 of the next day in every sentence).
- Each sentence is at most 82 characters including ``$`` and CR LF; a GGA/RMC that would
  be longer is re-rendered with fewer decimals of minutes (never fewer than 4).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Mapping
from datetime import date
from typing import TYPE_CHECKING, Any, ClassVar

from drivers.base import nmea_frame
from drivers.nmea import deg_to_nmea_lat, deg_to_nmea_lon
from navd.config import TARGET_SENTENCES, MavlinkOutputConfig, OutputConfig, TargetConfig
from navd.solution import ShipPose, Solution

if TYPE_CHECKING:
    from navd.outputs.survey import TargetSentences

#: longest legal sentence including ``$`` and CR LF [NMEA.adoc]
MAX_SENTENCE_LEN = 82
#: sentences this module can render (and the target sentences of navd.outputs.survey)
SENTENCE_TYPES = ("GGA", "RMC", "ZDA", "HDT", "VTG", "GST")
#: default GGA fix quality per solution mode; a mode not listed gives 0 (no fix)
DEFAULT_QUALITY: Mapping[str, int] = {
    "dead_reckoning": 6,
    "fused": 6,
    "coasting": 6,
}
#: below this speed over ground the course is meaningless and its field is left empty
COG_MIN_SPEED_MPS = 0.01
MPS_TO_KNOTS = 3600.0 / 1852.0
MPS_TO_KMH = 3.6
#: HDOP is clamped to this range (a 0.0 HDOP reads as "unknown" to some displays)
HDOP_MIN, HDOP_MAX = 0.1, 99.9
_MIN_DECIMALS = 4
#: values at or beyond these magnitudes are treated as unknown (empty field)
MAX_ALT_M = 100_000.0
MAX_GEOID_M = 1_000.0
MAX_SOG_MPS = 10_000.0
MAX_SIGMA_M = 10_000_000.0


def _finite(x: float | None) -> float | None:
    """``x`` as a float, or None when unknown (None, NaN, +-inf)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def fmt_fixed(x: float | None, decimals: int) -> str:
    """Fixed-point field, empty when unknown; never ``-0.00``."""
    v = _finite(x)
    if v is None:
        return ""
    s = f"{v:.{decimals}f}"
    if s.startswith("-") and not s.strip("-0."):
        s = s[1:]
    return s


def _bounded(x: float | None, limit: float) -> float | None:
    """``x`` if finite and ``|x| < limit``, else None: an absurd value (a bug upstream) is
    unknown, and cannot overflow the 82-character sentence."""
    v = _finite(x)
    return v if v is not None and abs(v) < limit else None


@functools.lru_cache(maxsize=8)
def _utc_parts(t_unix: float) -> tuple[str, date]:
    """(``hhmmss.ss``, date of the rounded time) from UNIX seconds (each sentence of a
    solution asks again: kept for the last few times).

    Rounded to centiseconds in integers first, so the time and the date always agree
    (23:59:59.996 -> 000000.00 of the next day)."""
    cs = round(t_unix * 100.0)
    day, cs_of_day = divmod(cs, 8_640_000)
    ordinal = _UNIX_EPOCH_ORDINAL + day
    if not 0 < ordinal <= _MAX_ORDINAL:  # as datetime arithmetic beyond its range raises
        raise OverflowError("date value out of range")
    d = date.fromordinal(ordinal)
    sec, cc = divmod(cs_of_day, 100)
    h, rest = divmod(sec, 3600)
    m, s = divmod(rest, 60)
    return f"{h:02d}{m:02d}{s:02d}.{cc:02d}", d


#: ``date(1970, 1, 1).toordinal()``, and the last day a ``date`` holds
_UNIX_EPOCH_ORDINAL = 719_163
_MAX_ORDINAL = date.max.toordinal()


def _sog_cog(sol: Solution) -> tuple[float | None, float | None]:
    """(speed over ground m/s, course over ground deg true) from the NED velocity."""
    if sol.vel_ned_mps is None:
        return None, None
    vn, ve = _finite(sol.vel_ned_mps[0]), _finite(sol.vel_ned_mps[1])
    if vn is None or ve is None:
        return None, None
    sog = math.hypot(vn, ve)
    if not sog < MAX_SOG_MPS:
        return None, None
    if sog < COG_MIN_SPEED_MPS:
        return sog, None
    return sog, math.degrees(math.atan2(ve, vn)) % 360.0


def error_ellipse(sol: Solution) -> tuple[float, float, float] | None:
    """(semi-major, semi-minor m, orientation deg) of the horizontal 1-sigma ellipse, None
    when a sigma is unknown. ``Solution`` has no north-east covariance, so the axes are the
    larger / smaller sigma, oriented 0 deg (north) or 90 deg (GST, $PTSAQ)."""
    sn, se = _bounded(sol.sigma_north_m, MAX_SIGMA_M), _bounded(sol.sigma_east_m, MAX_SIGMA_M)
    if sn is None or se is None:
        return None
    return max(sn, se), min(sn, se), 0.0 if sn >= se else 90.0


def _fmt_angle360(x: float | None, decimals: int) -> str:
    """An angle in [0, 360) with ``decimals``; 359.996 -> ``0.00``, not ``360.00``."""
    v = _finite(x)
    if v is None:
        return ""
    scale = 10**decimals
    units = round((v % 360.0) * scale) % (360 * scale)
    return fmt_fixed(units / scale, decimals)


class NmeaFormatter:
    """Render a :class:`Solution` as NMEA 0183 sentences (bytes, CR LF terminated).

    Parameters (all keyword, config-friendly)
    -----------------------------------------
    talker:
        Two-character talker id, default ``"IN"`` (integrated navigation).
    sentences:
        Which sentences, in output order; GGA is always included (added first if
        missing), except in a list with a target sentence (``TARGET_SENTENCES``,
        :mod:`navd.outputs.survey`): a chart plotter takes any GGA for its own ship.
        Default ``("GGA", "RMC", "ZDA")``.
    decimals:
        Decimals of minutes in lat/lon, default 5 (1e-5' = 1.9 cm of latitude);
        automatically reduced (not below 4) if a sentence would exceed 82 characters.
    hdop_scale_m:
        HDOP = horizontal DRMS error (m) / ``hdop_scale_m``; default 1.0, so HDOP reads
        as the 1-sigma horizontal error in metres. Clamped to [0.1, 99.9].
    hdop_decimals:
        Decimals of the HDOP field, default 1 (NMEA's ``x.x`` is a variable-length
        number); 2 keeps a scaled HDOP (``hdop_scale_m`` 9.5 for gpsd) fine enough.
    quality:
        Mode -> GGA quality overrides (merged over :data:`DEFAULT_QUALITY`), e.g.
        ``{"fused": 1}`` for a display that rejects quality 6. A mode mapped to 0 is
        output as no fix (empty position fields).
    target, label:
        How the target sentences name the vehicle (the target's ``target:`` mapping) and
        the TTM / TLL name when it gives none (the vehicle's name).
    """

    def __init__(
        self,
        talker: str = "IN",
        sentences: Iterable[str] = ("GGA", "RMC", "ZDA"),
        decimals: int = 5,
        hdop_scale_m: float = 1.0,
        quality: Mapping[str, int] | None = None,
        hdop_decimals: int = 1,
        no_fix_gga: bool = True,
        target: TargetConfig | None = None,
        label: str = "rov",
    ) -> None:
        if len(talker) != 2 or not talker.isascii() or not talker.isalnum():
            raise ValueError(f"talker must be 2 ASCII letters/digits, got {talker!r}")
        wanted = [s.upper() for s in sentences]
        valid = SENTENCE_TYPES + TARGET_SENTENCES
        unknown = [s for s in wanted if s not in valid]
        if unknown:
            raise ValueError(f"unknown NMEA sentence(s) {unknown}; valid: {valid}")
        as_target = any(s in TARGET_SENTENCES for s in wanted)
        if "GGA" not in wanted and not as_target:
            wanted.insert(0, "GGA")
        if not _MIN_DECIMALS <= decimals <= 9:
            raise ValueError(f"decimals must be {_MIN_DECIMALS}..9, got {decimals}")
        if not hdop_scale_m > 0:
            raise ValueError(f"hdop_scale_m must be > 0, got {hdop_scale_m}")
        if not 1 <= hdop_decimals <= 3:
            raise ValueError(f"hdop_decimals must be 1..3, got {hdop_decimals}")
        qmap = dict(DEFAULT_QUALITY)
        for mode, q in (quality or {}).items():
            if not 0 <= int(q) <= 8:
                raise ValueError(f"GGA quality must be 0..8, got {q} for mode {mode!r}")
            qmap[mode] = int(q)
        self.talker = talker.upper()
        self.sentences: tuple[str, ...] = tuple(dict.fromkeys(wanted))
        self.decimals = decimals
        self.hdop_scale_m = float(hdop_scale_m)
        self.hdop_decimals = int(hdop_decimals)
        self.quality_map: dict[str, int] = qmap
        #: False: no GGA while there is no position (gpsd 3.22 then reports no flicker
        #: after a no-fix period: docs/nmea-output.md)
        self.no_fix_gga = bool(no_fix_gga)
        #: the target sentences' renderer (None: none listed)
        self.targets: TargetSentences | None = None
        if as_target:
            from navd.outputs.survey import TargetSentences

            self.targets = TargetSentences(self.sentences, target, label, decimals)
        #: whether :meth:`solution` wants the ship's pose at the solution's time (TTM, a
        #: $PSIMSSB from the ship's reference point): the pipeline passes it as ``ship``
        self.wants_ship = self.targets is not None and self.targets.wants_ship
        self._kept_position: tuple[tuple[Any, ...], list[str]] | None = None

    # ------------------------------------------------------------------ helpers

    def quality(self, sol: Solution) -> int:
        """GGA quality: the mode's mapped value, 0 when there is no usable position
        (lat/lon None, NaN, infinite, or latitude beyond +-90)."""
        lat = _finite(sol.lat_deg)
        if lat is None or abs(lat) > 90.0 or _finite(sol.lon_deg) is None:
            return 0
        return self.quality_map.get(sol.mode, 0)

    def hdop(self, sol: Solution) -> float | None:
        """HDOP from the horizontal sigmas (DRMS / hdop_scale_m), None if unknown."""
        sn, se = _finite(sol.sigma_north_m), _finite(sol.sigma_east_m)
        if sn is None or se is None:
            return None
        low = 10.0**-self.hdop_decimals  # HDOP_MIN at one decimal: 0.0 reads as unknown
        return min(HDOP_MAX, max(low, math.hypot(sn, se) / self.hdop_scale_m))

    def _frame(self, kind: str, fields: list[str]) -> bytes:
        return nmea_frame(",".join([self.talker + kind, *fields]))

    def lat_lon(self, sol: Solution) -> tuple[float, float] | None:
        """(lat, lon wrapped into [-180, 180]) deg of a solution with a position (a GGA
        quality above 0), else None."""
        if self.quality(sol) == 0:
            return None
        assert sol.lat_deg is not None and sol.lon_deg is not None
        lon_deg = float(sol.lon_deg)
        if not -180.0 <= lon_deg <= 180.0:
            lon_deg = (lon_deg + 180.0) % 360.0 - 180.0  # wrap, e.g. 180.0000001 -> -179.9999999
        return float(sol.lat_deg), lon_deg

    def _position(self, sol: Solution, decimals: int) -> list[str]:
        """The four position fields (GGA and RMC of one solution share them: kept)."""
        key = (sol.lat_deg, sol.lon_deg, sol.mode, decimals)
        kept = self._kept_position
        if kept is not None and kept[0] == key:
            return kept[1]
        fields = self._position_fields(sol, decimals)
        self._kept_position = (key, fields)
        return fields

    def _position_fields(self, sol: Solution, decimals: int) -> list[str]:
        pos = self.lat_lon(sol)
        if pos is None:
            return ["", "", "", ""]
        # drivers.nmea's formatters round once, in integer units, so 59.9999996' carries
        lat, ns = deg_to_nmea_lat(pos[0], decimals)
        lon, ew = deg_to_nmea_lon(pos[1], decimals)
        return [lat, ns, lon, ew]

    def _fit(self, build: Callable[[int], bytes]) -> bytes:
        """Render with the configured decimals, fewer if the sentence is too long."""
        out = build(self.decimals)
        d = self.decimals
        while len(out) > MAX_SENTENCE_LEN and d > _MIN_DECIMALS:
            d -= 1
            out = build(d)
        return out

    # ------------------------------------------------------------------ sentences

    def gga(self, sol: Solution) -> bytes:
        """GGA: time, position, quality, (no sats), HDOP, alt MSL = -depth, geoid sep."""
        hms, _ = _utc_parts(sol.t_valid)
        q = self.quality(sol)
        alt = None
        if q:
            depth = _finite(sol.depth_m)
            h, n = _finite(sol.height_ellipsoid_m), _finite(sol.geoid_sep_m)
            if depth is not None:
                alt = -depth  # the sea surface is taken as MSL (tide / MDT ignored)
            elif h is not None and n is not None:
                alt = h - n
        hdop = self.hdop(sol) if q else None
        alt_s = fmt_fixed(_bounded(alt, MAX_ALT_M), 2)
        geoid_s = fmt_fixed(_bounded(sol.geoid_sep_m, MAX_GEOID_M), 2) if q else ""

        def build(d: int) -> bytes:
            return self._frame(
                "GGA",
                [
                    hms,
                    *self._position(sol, d),
                    str(q),
                    "",  # satellites in use: none, this is not a GNSS fix
                    fmt_fixed(hdop, self.hdop_decimals),
                    alt_s,
                    "M" if alt_s else "",
                    geoid_s,
                    "M" if geoid_s else "",
                    "",  # age of differential corrections
                    "",  # differential station id
                ],
            )

        return self._fit(build)

    def rmc(self, sol: Solution) -> bytes:
        """RMC: status A/V, position, SOG (kn), COG (deg T), date, FAA mode E / N."""
        hms, dt = _utc_parts(sol.t_valid)
        valid = self.quality(sol) > 0
        sog, cog = _sog_cog(sol) if valid else (None, None)

        def build(d: int) -> bytes:
            return self._frame(
                "RMC",
                [
                    hms,
                    "A" if valid else "V",
                    *self._position(sol, d),
                    fmt_fixed(None if sog is None else sog * MPS_TO_KNOTS, 2),
                    _fmt_angle360(cog, 1),
                    f"{dt.day:02d}{dt.month:02d}{dt.year % 100:02d}",
                    "",  # magnetic variation
                    "",
                    "E" if valid else "N",  # FAA mode: estimated (dead reckoning)
                ],
            )

        return self._fit(build)

    def zda(self, sol: Solution) -> bytes:
        """ZDA: UTC time, day, month, 4-digit year, local zone 00:00."""
        hms, dt = _utc_parts(sol.t_valid)
        return self._frame("ZDA", [hms, f"{dt.day:02d}", f"{dt.month:02d}", f"{dt.year:04d}",
                                   "00", "00"])

    def hdt(self, sol: Solution) -> bytes:
        """HDT: true heading (empty field when unknown)."""
        return self._frame("HDT", [_fmt_angle360(sol.heading_deg, 2), "T"])

    def vtg(self, sol: Solution) -> bytes:
        """VTG: COG true, (no magnetic), SOG knots and km/h, FAA mode E / N."""
        valid = self.quality(sol) > 0
        sog, cog = _sog_cog(sol) if valid else (None, None)
        return self._frame(
            "VTG",
            [
                _fmt_angle360(cog, 1),
                "T",
                "",
                "M",
                fmt_fixed(None if sog is None else sog * MPS_TO_KNOTS, 2),
                "N",
                fmt_fixed(None if sog is None else sog * MPS_TO_KMH, 2),
                "K",
                "E" if valid else "N",
            ],
        )

    def gst(self, sol: Solution) -> bytes:
        """GST: 1-sigma errors (m). No pseudoranges, so the RMS field is empty; without a
        north-east covariance the error ellipse axes are the larger / smaller sigma,
        oriented 0 deg (north) or 90 deg."""
        hms, _ = _utc_parts(sol.t_valid)
        sn, se = _bounded(sol.sigma_north_m, MAX_SIGMA_M), _bounded(sol.sigma_east_m, MAX_SIGMA_M)
        sd = _bounded(sol.sigma_down_m, MAX_SIGMA_M)
        ellipse = error_ellipse(sol)
        major, minor, orient = ellipse if ellipse is not None else (None, None, None)

        def build(d: int) -> bytes:
            sig = [fmt_fixed(x, d) for x in (major, minor)]
            sig += [fmt_fixed(orient, 1)] + [fmt_fixed(x, d) for x in (sn, se, sd)]
            return self._frame("GST", [hms, "", *sig])

        out = build(3)
        for d in (2, 1, 0):  # huge sigmas: fewer decimals rather than > 82 characters
            if len(out) <= MAX_SENTENCE_LEN:
                break
            out = build(d)
        return out

    def format_sentences(self, sol: Solution, ship: ShipPose | None = None) -> list[bytes]:
        """Every configured sentence for ``sol``, in order (no GGA without a position
        when ``no_fix_gga`` is False; a target sentence only where it can be made:
        :mod:`navd.outputs.survey`). ``ship``: the ship at ``sol.t_valid`` (TTM)."""
        kinds = self.sentences
        if not self.no_fix_gga and self.quality(sol) == 0:
            kinds = tuple(k for k in kinds if k != "GGA")
        targets = self.targets
        if targets is None:
            return [getattr(self, kind.lower())(sol) for kind in kinds]
        pos = self.lat_lon(sol)
        out: list[bytes] = []
        for kind in kinds:
            if kind in TARGET_SENTENCES:
                line = targets.render(kind, sol, pos, ship)
                if line is not None:
                    out.append(line)
            else:
                out.append(getattr(self, kind.lower())(sol))
        return out

    def format(self, sol: Solution, ship: ShipPose | None = None) -> bytes:
        """Every configured sentence for ``sol``, concatenated (one write / datagram)."""
        return b"".join(self.format_sentences(sol, ship))

    @property
    def withheld(self) -> dict[str, int]:
        """Target sentences not sent, by sentence and reason (``TTM.no_ship``, ...)."""
        return self.targets.withheld if self.targets is not None else {}

    # ------------------------------------------------------------------ Formatter

    #: the pipeline passes no sensor summary to NMEA (its sentences have no place for it)
    wants_sensors: ClassVar[bool] = False

    @classmethod
    def from_config(cls, target: OutputConfig, source: str | None = None) -> NmeaFormatter:
        if isinstance(target, MavlinkOutputConfig):
            raise TypeError("an NMEA formatter needs an NMEA output target")
        return cls(talker=target.talker, sentences=target.sentences, decimals=target.decimals,
                   hdop_scale_m=target.hdop_scale_m, hdop_decimals=target.hdop_decimals,
                   quality=target.quality or None, no_fix_gga=target.no_fix_gga,
                   target=target.target, label=source or "rov")

    def solution(
        self, sol: Solution, sensors: Mapping[str, Any] | None = None,
        ship: ShipPose | None = None,
    ) -> bytes:
        """:meth:`format` (the :class:`navd.outputs.Formatter` interface)."""
        return self.format(sol, ship)

    #: the no-fix sentences go to every NMEA target, with or without ``status: true``
    status_opt_in: ClassVar[bool] = False
    #: the modes in which the pipeline has no solution to send (docs/nmea-output.md)
    NO_SOLUTION_MODES: ClassVar[frozenset[str | None]] = frozenset({None, "init", "no_fix"})

    def status(
        self,
        t_unix: float,
        mode: str | None = None,
        sensors: Mapping[str, Any] | None = None,
        counters: Mapping[str, Any] | None = None,
        **sections: Any,
    ) -> list[bytes]:
        """While there is no solution to send (none yet, or the last one is older than the
        pipeline's solution timeout: ``mode`` None, ``init`` or ``no_fix``), the no-fix
        sentences at time ``t_unix``, once per status period: a GNSS receiver without a
        fix keeps sending GGA with quality 0, and a display then shows "no fix" instead of
        holding the last position. With a solution: nothing (the solutions carry it)."""
        if mode not in self.NO_SOLUTION_MODES:
            return []
        out = self.format(Solution(t_unix, None, None, None, None, mode="no_fix"))
        return [out] if out else []  # TTM, TLL, VDM alone: nothing without a position
