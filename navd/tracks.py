"""Track files written by ``navd replay``: CSV, GeoJSON and KML, chosen by extension.

Deterministic: fixed column order, fixed decimals (positions 1e-9 deg = 0.1 mm, metres to
0.1 mm, degrees to 1e-4, times to 1 us), ``\\n`` line ends, no timestamps of the run
itself. The same solutions always give the same bytes, so replays can be compared by
hashing their track files. Unknown values are empty CSV fields / JSON ``null``, never 0.

- ``.csv``: one row per solution, :data:`TRACK_COLUMNS` (``time_utc``: ISO 8601 UTC);
  with a :class:`UtmGrid` also :data:`UTM_COLUMNS` (easting/northing through pyproj, for
  GIS).
- ``.geojson``: a FeatureCollection (RFC 7946, lon/lat order, WGS-84) with one
  ``LineString`` per run of solutions that have a position (a ``no_fix`` interval splits
  the track), coordinates ``[lon, lat, -depth]``, each point's time in ``coordTimes``.
- ``.kml``: the same segments as ``LineString`` placemarks (clamped to the ground: KML
  viewers cannot draw below the sea surface; depth is in the description) with their
  ``TimeSpan``.

Written as the solutions come (:func:`open_track`, a :class:`TrackWriter`), so a replay
holds no track in memory; :func:`write_track` / :func:`track_csv` write a whole list (the
same bytes). USBL fixes (:class:`FixLogWriter`, :func:`write_usbl_fixes`) are CSV,
:data:`FIX_COLUMNS`, one row per fix. Output paths are checked before the work
(:func:`check_output_path`); a directory that does not exist is never created.
"""

from __future__ import annotations

import datetime as dt
import functools
import io
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any
from xml.sax.saxutils import escape

from drivers import utm
from drivers.messages import UsblFix
from navd.solution import FixRecord, Solution

TRACK_COLUMNS = (
    "t_unix",
    "lat_deg",
    "lon_deg",
    "depth_m",
    "sigma_north_m",
    "sigma_east_m",
    "sigma_depth_m",
    "heading_deg",
    "mode",
    "time_utc",
)
FIX_COLUMNS = (
    "t_valid_unix",
    "t_rx_unix",
    "frame_number",
    "beacon_id",
    "lat_deg",
    "lon_deg",
    "depth_m",
    "hydrophone_flags",
    "accepted",
    "nis",
    "sigma_m",
    "slant_range_m",
    "reason",
    "source",
    "resid_north_m",
    "resid_east_m",
)
TRACK_FORMATS = (".csv", ".geojson", ".kml")

DEC_T = 6
DEC_LATLON = 9
DEC_M = 4
DEC_DEG = 4


def fmt(x: float | None, decimals: int) -> str:
    """A fixed-decimals number, '' for None/NaN/inf; never ``-0.000``."""
    if x is None:
        return ""
    v = float(x)
    if not math.isfinite(v):
        return ""
    s = f"{v:.{decimals}f}"
    if s.startswith("-") and float(s) == 0.0:
        s = s[1:]
    return s


def fmt_heading(x: float | None) -> str:
    """Heading 0..360 to :data:`DEC_DEG` decimals; 359.99996 prints as 0.0000, not 360."""
    s = fmt(x, DEC_DEG)
    if s and float(s) >= 360.0:
        s = fmt(float(s) - 360.0, DEC_DEG)
    return s


def _num(x: float | None, decimals: int) -> float | None:
    if x is None or not math.isfinite(float(x)):
        return None
    return round(float(x), decimals) + 0.0


def iso_utc(x: float | None, decimals: int = DEC_T) -> str:
    """ISO 8601 UTC (``2024-06-01T12:00:00.123456Z``) of UNIX seconds, from the same
    rounding :func:`fmt` gives them (so it always agrees with the ``t_unix`` column to the
    last digit); '' for None/NaN/inf."""
    return _iso_of(fmt(x, decimals), decimals)


def _iso_of(s: str, decimals: int) -> str:
    """:func:`iso_utc` of the number ``fmt`` printed as ``s``."""
    if not s:
        return ""
    whole, _, frac = s.partition(".")
    sec = int(whole)
    if s.startswith("-") and frac.strip("0"):  # -0.5 s is 23:59:59.5 the day before
        sec -= 1
        frac = f"{10**decimals - int(frac):0{decimals}d}"
    day, sod = divmod(sec, 86_400)
    ymd = _day_text(day)
    if ymd is None:  # strftime's own %Y before year 1000, datetime's OverflowError beyond
        stamp = (dt.datetime(1970, 1, 1, tzinfo=dt.UTC) + dt.timedelta(seconds=sec)).strftime(
            "%Y-%m-%dT%H:%M:%S")
    else:
        h, rest = divmod(sod, 3600)
        m, sc = divmod(rest, 60)
        stamp = f"{ymd}T{h:02d}:{m:02d}:{sc:02d}"
    return f"{stamp}.{frac}Z" if frac else f"{stamp}Z"


@functools.lru_cache(maxsize=4)
def _day_text(day: int) -> str | None:
    """``YYYY-MM-DD`` of day ``day`` since 1970-01-01 (a track's rows share a few days: kept),
    None before year 1000 or beyond ``datetime``'s range."""
    ordinal = _UNIX_EPOCH_ORDINAL + day
    if not 0 < ordinal <= _MAX_ORDINAL:
        return None
    d = dt.date.fromordinal(ordinal)
    return None if d.year < 1000 else f"{d.year:04d}-{d.month:02d}-{d.day:02d}"


#: ``date(1970, 1, 1).toordinal()``, and the last day a ``date`` holds
_UNIX_EPOCH_ORDINAL = 719_163
_MAX_ORDINAL = dt.date.max.toordinal()


@dataclass(frozen=True)
class UtmGrid:
    """Easting/northing columns of a CSV track: a zone given (``31``, ``31N``, ``31S``),
    or ``auto``: the standard zone of the first position (``zone`` None until then).
    The projection is PROJ's (:mod:`drivers.utm`, pyproj)."""

    zone: int | None = None
    hemisphere: str | None = None  # N / S; None: from the first position's latitude

    @classmethod
    def parse(cls, spec: str) -> UtmGrid:
        """``auto``, ``ZONE`` or ``ZONE`` + ``N``/``S`` (ValueError naming the problem)."""
        text = spec.strip().upper()
        if text == "AUTO":
            return cls()
        hemi = text[-1] if text[-1:] in ("N", "S") else None
        digits = text[:-1] if hemi else text
        if not digits.isdigit():
            raise ValueError(f"--utm {spec!r}: expected auto, or a zone 1..60 with an "
                             "optional N or S (e.g. 31N)")
        if not 1 <= int(digits) <= 60:
            raise ValueError(f"--utm {spec!r}: the zone must be 1..60")
        return cls(int(digits), hemi)

    def resolved(self, lat_deg: float, lon_deg: float) -> tuple[int, str]:
        """(zone, hemisphere) for a track whose first position is (lat, lon)."""
        zone = self.zone if self.zone is not None else utm.zone_of(lon_deg)
        return zone, self.hemisphere or ("N" if lat_deg >= 0.0 else "S")


UTM_COLUMNS = ("utm_zone", "easting_m", "northing_m")


class TrackWriter:
    """A track file written as the solutions come (:meth:`add`), closed by :meth:`close`
    (or as a context manager): the same bytes as the whole list written at once, with
    nothing held in memory but the current segment's summary (GeoJSON and KML keep a
    segment's times / coordinates in a spooled temporary file until it ends). Subclasses:
    :class:`CsvTrack`, :class:`GeoJsonTrack`, :class:`KmlTrack`; :func:`open_track`
    chooses by extension."""

    def __init__(self, out: IO[str], owns: bool = False) -> None:
        self.out = out
        self._owns = owns
        self.count = 0
        self.closed = False

    def add(self, sol: Solution) -> None:
        self.count += 1
        self._add(sol)

    def extend(self, solutions: Iterable[Solution]) -> None:
        for s in solutions:
            self.add(s)

    def _add(self, sol: Solution) -> None:
        raise NotImplementedError

    def _end(self) -> None:
        """Write what completes the file."""

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._end()
        finally:
            if self._owns:
                self.out.close()

    def __enter__(self) -> TrackWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CsvTrack(TrackWriter):
    """:data:`TRACK_COLUMNS` (``time_utc`` the same instant as ``t_unix`` in ISO 8601
    UTC), with ``utm`` also :data:`UTM_COLUMNS` (empty until the first position)."""

    def __init__(self, out: IO[str], owns: bool = False, utm_grid: UtmGrid | None = None) -> None:
        super().__init__(out, owns)
        self.utm = utm_grid
        self._zone: tuple[int, str] | None = None
        head = TRACK_COLUMNS + (UTM_COLUMNS if utm_grid is not None else ())
        out.write(",".join(head) + "\n")

    def _add(self, s: Solution) -> None:
        row = track_row(s)
        if self.utm is not None:
            row += self._grid(s)
        self.out.write(",".join(row) + "\n")

    def _grid(self, s: Solution) -> list[str]:
        if s.lat_deg is None or s.lon_deg is None:
            return ["", "", ""]
        if self._zone is None:
            assert self.utm is not None
            self._zone = self.utm.resolved(s.lat_deg, s.lon_deg)
        zone, hemi = self._zone
        try:
            e, n = utm.from_geodetic(s.lat_deg, s.lon_deg, zone, hemi)
        except ValueError:  # beyond where PROJ projects this zone
            return [f"{zone}{hemi}", "", ""]
        return [f"{zone}{hemi}", fmt(e, DEC_M), fmt(n, DEC_M)]


class _Segmented(TrackWriter):
    """Runs of solutions with a position (:func:`segments`), one at a time."""

    def __init__(self, out: IO[str], owns: bool = False) -> None:
        super().__init__(out, owns)
        self._n = 0  # solutions in the open segment
        self.segments = 0
        self._first: Solution | None = None
        self._last: Solution | None = None
        self._spool: IO[str] | None = None

    def _add(self, s: Solution) -> None:
        if s.lat_deg is None or s.lon_deg is None:
            if self._n:
                self._close_segment()
            return
        if not self._n:
            self._first = s
            self._spool = tempfile.SpooledTemporaryFile(  # noqa: SIM115 - closed below
                max_size=1 << 20, mode="w+", encoding="utf-8", newline="\n")
            self._open_segment(s)
        self._point(s, self._n)
        self._n += 1
        self._last = s

    def _close_segment(self) -> None:
        assert self._spool is not None
        try:
            self._segment_done()
        finally:
            self._spool.close()
            self._spool = None
            self._n = 0
            self.segments += 1

    def _copy_spool(self) -> None:
        assert self._spool is not None
        self._spool.seek(0)
        shutil.copyfileobj(self._spool, self.out)

    def _end(self) -> None:
        if self._n:
            self._close_segment()
        self._footer()

    def _open_segment(self, s: Solution) -> None: ...
    def _point(self, s: Solution, i: int) -> None: ...
    def _segment_done(self) -> None: ...
    def _footer(self) -> None: ...


class GeoJsonTrack(_Segmented):
    """A FeatureCollection, one LineString feature per segment; each feature's
    ``coordTimes`` (the GeoJSON convention of togeojson and GPX converters) gives every
    point's time in ISO 8601 UTC."""

    def __init__(self, out: IO[str], owns: bool = False) -> None:
        super().__init__(out, owns)
        self._modes: set[str] = set()
        out.write('{"type":"FeatureCollection","features":[')

    def _open_segment(self, s: Solution) -> None:
        self._modes = set()
        self.out.write("," if self.segments else "")
        self.out.write('{"type":"Feature","geometry":{"type":"LineString","coordinates":[')

    def _point(self, s: Solution, i: int) -> None:
        assert self._spool is not None
        sep = "," if i else ""
        self.out.write(sep + json.dumps(_coord(s), separators=(",", ":"), allow_nan=False))
        self._spool.write(f'{sep}"{iso_utc(s.t_valid)}"')
        self._modes.add(s.mode)

    def _segment_done(self) -> None:
        assert self._first is not None and self._last is not None
        props = {
            "t_start_unix": _num(self._first.t_valid, DEC_T),
            "t_end_unix": _num(self._last.t_valid, DEC_T),
            "t_start_utc": iso_utc(self._first.t_valid),
            "t_end_utc": iso_utc(self._last.t_valid),
            "solutions": self._n,
            "modes": sorted(self._modes),
        }
        text = json.dumps(props, separators=(",", ":"), allow_nan=False)
        self.out.write(']},"properties":' + text[:-1] + ',"coordTimes":[')
        self._copy_spool()
        self.out.write("]}}")

    def _footer(self) -> None:
        self.out.write("]}\n")


class KmlTrack(_Segmented):
    """One ``LineString`` placemark per segment (clamped to the ground: KML viewers cannot
    draw below the sea surface), its ``TimeSpan`` and description in ISO 8601 UTC."""

    def __init__(self, out: IO[str], owns: bool = False, name: str = "navd track") -> None:
        super().__init__(out, owns)
        self._depth: tuple[float, float] | None = None
        out.write("\n".join([
            '<?xml version="1.0" encoding="UTF-8"?>',
            '<kml xmlns="http://www.opengis.net/kml/2.2">',
            "<Document>",
            f"<name>{escape(name)}</name>",
            '<Style id="track"><LineStyle><color>ff0000ff</color><width>2</width></LineStyle>'
            "</Style>",
        ]) + "\n")

    def _open_segment(self, s: Solution) -> None:
        self._depth = None

    def _point(self, s: Solution, i: int) -> None:
        assert self._spool is not None
        self._spool.write(("" if i == 0 else " ")
                          + f"{fmt(s.lon_deg, DEC_LATLON)},{fmt(s.lat_deg, DEC_LATLON)},0")
        d = s.depth_m
        if d is not None:
            lo_hi = self._depth
            self._depth = (d, d) if lo_hi is None else (min(lo_hi[0], d), max(lo_hi[1], d))

    def _segment_done(self) -> None:
        assert self._first is not None and self._last is not None
        t0, t1 = self._first.t_valid, self._last.t_valid
        desc = (f"{iso_utc(t0, 3)} .. {iso_utc(t1, 3)} UTC ({fmt(t0, 3)} .. {fmt(t1, 3)} UNIX "
                f"s), {self._n} solutions")
        if self._depth is not None:
            desc += f", depth {fmt(self._depth[0], 2)} .. {fmt(self._depth[1], 2)} m"
        self.out.write("\n".join([
            "<Placemark>",
            f"<name>segment {self.segments + 1}</name>",
            f"<description>{escape(desc)}</description>",
            f"<TimeSpan><begin>{iso_utc(t0)}</begin><end>{iso_utc(t1)}</end></TimeSpan>",
            "<styleUrl>#track</styleUrl>",
            "<LineString><tessellate>1</tessellate><altitudeMode>clampToGround</altitudeMode>",
            "<coordinates>",
        ]))
        self._copy_spool()
        self.out.write("</coordinates>\n</LineString>\n</Placemark>\n")

    def _footer(self) -> None:
        self.out.write("</Document>\n</kml>\n")


def track_row(s: Solution) -> list[str]:
    """One CSV row (strings) of a track, :data:`TRACK_COLUMNS` order."""
    t = fmt(s.t_valid, DEC_T)
    return [
        t,
        fmt(s.lat_deg, DEC_LATLON),
        fmt(s.lon_deg, DEC_LATLON),
        fmt(s.depth_m, DEC_M),
        fmt(s.sigma_north_m, DEC_M),
        fmt(s.sigma_east_m, DEC_M),
        fmt(s.sigma_down_m, DEC_M),
        fmt_heading(s.heading_deg),
        s.mode,
        _iso_of(t, DEC_T),
    ]


def track_rows(solutions: Iterable[Solution]) -> list[list[str]]:
    """The CSV rows (strings) of a track, :data:`TRACK_COLUMNS` order."""
    return [track_row(s) for s in solutions]


def _to_text(make: Callable[[IO[str]], TrackWriter], solutions: Iterable[Solution]) -> str:
    buf = io.StringIO()
    with make(buf) as w:
        w.extend(solutions)
    return buf.getvalue()


def track_csv(solutions: Iterable[Solution], utm_grid: UtmGrid | None = None) -> str:
    return _to_text(lambda f: CsvTrack(f, utm_grid=utm_grid), solutions)


def segments(solutions: Sequence[Solution]) -> list[list[Solution]]:
    """Runs of consecutive solutions that have a horizontal position."""
    out: list[list[Solution]] = []
    cur: list[Solution] = []
    for s in solutions:
        if s.lat_deg is None or s.lon_deg is None:
            if cur:
                out.append(cur)
                cur = []
            continue
        cur.append(s)
    if cur:
        out.append(cur)
    return out


def _coord(s: Solution) -> list[float | None]:
    c: list[float | None] = [_num(s.lon_deg, DEC_LATLON), _num(s.lat_deg, DEC_LATLON)]
    if s.depth_m is not None:
        c.append(_num(-s.depth_m, DEC_M))
    return c


def track_geojson(solutions: Iterable[Solution]) -> str:
    return _to_text(GeoJsonTrack, solutions)


def track_kml(solutions: Iterable[Solution], name: str = "navd track") -> str:
    return _to_text(lambda f: KmlTrack(f, name=name), solutions)


def check_output_path(path: str | os.PathLike[str], what: str) -> Path:
    """A file a command will write, checked before the work: its directory exists and is
    a directory (it is never created: a mistyped path is said, not made), the file is not
    a directory. ValueError naming ``what`` (the option) and the problem."""
    p = Path(path)
    parent = p.parent
    if p.is_dir():
        raise ValueError(f"{what} {p}: is a directory")
    if not parent.exists():
        raise ValueError(f"{what} {p}: no such directory {parent}")
    if not parent.is_dir():
        raise ValueError(f"{what} {p}: {parent} is not a directory")
    return p


def check_track_path(path: str | os.PathLike[str], what: str = "--track") -> Path:
    """:func:`check_output_path` and a known extension (:data:`TRACK_FORMATS`)."""
    p = Path(path)
    if p.suffix.lower() not in (*TRACK_FORMATS, ".json"):
        raise ValueError(
            f"{what} {p}: unknown track format {p.suffix.lower() or '(no extension)'!r}; "
            f"use one of {', '.join(TRACK_FORMATS)}")
    return check_output_path(p, what)


def open_track(path: str | os.PathLike[str], utm_grid: UtmGrid | None = None) -> TrackWriter:
    """A :class:`TrackWriter` for ``path`` in the format its extension names
    (:data:`TRACK_FORMATS`; ``utm_grid``: easting/northing columns in a CSV); a
    ValueError for another extension or a directory that does not exist (never created),
    an OSError when the file cannot be opened."""
    p = check_track_path(path, "track")
    ext = p.suffix.lower()
    f = open(p, "w", encoding="utf-8", newline="\n")  # noqa: SIM115 - the writer closes it
    try:
        if ext == ".csv":
            return CsvTrack(f, owns=True, utm_grid=utm_grid)
        if ext in (".geojson", ".json"):
            return GeoJsonTrack(f, owns=True)
        return KmlTrack(f, owns=True, name=p.stem)
    except BaseException:
        f.close()
        raise


def write_track(path: str | os.PathLike[str], solutions: Iterable[Solution],
                utm_grid: UtmGrid | None = None) -> Path:
    """Write ``solutions`` to ``path`` in the format its extension names
    (:data:`TRACK_FORMATS`); a ValueError for any other extension."""
    with open_track(path, utm_grid) as w:
        w.extend(solutions)
    return Path(path)


# --------------------------------------------------------------------------- USBL fixes


def _bool(v: bool | None) -> str:
    if v is None:
        return ""
    return "1" if v else "0"


def fix_row(rec: FixRecord | UsblFix, raw: UsblFix | None = None) -> list[str]:
    """One CSV row for an absolute fix: a raw :class:`UsblFix`, or a tracker's
    :class:`~navd.solution.FixRecord` (the decision, USBL or vehicle GNSS: ``source``,
    with its residual before it was applied) completed by ``raw``, the USBL telegram it
    was made on (frame number, depth, hydrophone flags)."""
    if isinstance(rec, UsblFix):
        tel: UsblFix | None = rec
        decision: FixRecord | None = None
    else:
        tel, decision = raw, rec
    return [
        fmt(rec.t_valid, DEC_T),
        fmt(rec.t_rx, DEC_T),
        "" if tel is None else str(int(tel.frame_number)),
        str(int(rec.beacon_id)),
        fmt(rec.lat_deg, DEC_LATLON),
        fmt(rec.lon_deg, DEC_LATLON),
        fmt(None if tel is None else tel.depth_m, DEC_M),
        "" if tel is None else f"{int(tel.hydrophone_flags):X}",
        _bool(None if decision is None else decision.accepted),
        fmt(None if decision is None else decision.nis, 4),
        fmt(None if decision is None else decision.sigma_m, DEC_M),
        fmt(None if decision is None else decision.slant_range_m, 2),
        "" if decision is None else decision.reason.replace(",", ";"),
        "usbl" if decision is None else decision.source,
        fmt(None if decision is None else decision.resid_north_m, DEC_M),
        fmt(None if decision is None else decision.resid_east_m, DEC_M),
    ]


def fix_key(f: FixRecord | UsblFix) -> tuple[float, int]:
    """What a fix record and the telegram it was made on share: ``t_valid`` (ms), beacon."""
    return round(float(f.t_valid), 3), f.beacon_id


class FixLogWriter:
    """The fix log (:data:`FIX_COLUMNS`) written row by row (:meth:`add`, :func:`fix_row`)."""

    def __init__(self, path: str | os.PathLike[str] | IO[str]) -> None:
        if isinstance(path, (str, os.PathLike)):
            p = check_output_path(path, "fix log")
            self.out: IO[str] = open(p, "w", encoding="utf-8", newline="\n")  # noqa: SIM115
            self._owns = True
        else:
            self.out, self._owns = path, False
        self.count = 0
        self.out.write(",".join(FIX_COLUMNS) + "\n")

    def add(self, rec: FixRecord | UsblFix, raw: UsblFix | None = None) -> None:
        self.out.write(",".join(fix_row(rec, raw)) + "\n")
        self.count += 1

    def close(self) -> None:
        if self._owns and not self.out.closed:
            self.out.close()

    def __enter__(self) -> FixLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def usbl_fixes_csv(
    records: Iterable[FixRecord | UsblFix], raw: Iterable[UsblFix] = ()
) -> str:
    buf = io.StringIO()
    _fix_log(buf, records, raw)
    return buf.getvalue()


def write_usbl_fixes(
    path: str | os.PathLike[str],
    records: Iterable[FixRecord | UsblFix],
    raw: Iterable[UsblFix] = (),
) -> Path:
    """Write USBL fixes (raw UsblFix, or a tracker's fix records) as CSV,
    :data:`FIX_COLUMNS`; ``raw`` (the UsblFix messages) completes the records with the
    telegram's fields (frame number, depth, hydrophone flags), matched by ``t_valid`` and
    beacon."""
    _fix_log(path, records, raw)
    return Path(path)


def _fix_log(out: str | os.PathLike[str] | IO[str], records: Iterable[FixRecord | UsblFix],
             raw: Iterable[UsblFix]) -> None:
    by_key = {fix_key(f): f for f in raw}
    with FixLogWriter(out) as w:
        for r in records:
            w.add(r, by_key.get(fix_key(r)))


def read_track_csv(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The rows of a track CSV as dicts of strings (for tests and tools)."""
    text = Path(path).read_text(encoding="utf-8").splitlines()
    head = text[0].split(",")
    return [dict(zip(head, line.split(","), strict=True)) for line in text[1:] if line]


# --------------------------------------------------------------------------- truth


def load_truth(path: str | os.PathLike[str], max_rows: int | None = None) -> dict[str, Any]:
    """A simulator ``truth.csv`` as numpy arrays by column (at least ``t_unix``,
    ``lat_deg``, ``lon_deg``, ``depth_m``); with ``max_rows``, every k-th row (and the
    last) so that at most about that many are read (a plot of a long dive)."""
    import numpy as np

    with open(path, encoding="utf-8") as f:
        head = f.readline().strip().split(",")
        if max_rows is None:
            data = np.loadtxt(f, delimiter=",", ndmin=2)
        else:
            n = sum(1 for _ in f)
            stride = max(1, -(-n // max_rows))
            f.seek(0)
            f.readline()
            rows = [line for i, line in enumerate(f) if i % stride == 0 or i == n - 1]
            data = np.loadtxt(rows, delimiter=",", ndmin=2)
    return {name: data[:, i] for i, name in enumerate(head)}


def _radii(lat_rad: Any) -> tuple[Any, Any]:
    """WGS-84 meridian and prime-vertical radii of curvature (m)."""
    import numpy as np

    a, e2 = 6378137.0, 6.69437999014e-3
    s2 = np.sin(lat_rad) ** 2
    n = a / np.sqrt(1.0 - e2 * s2)
    return n * (1.0 - e2) / (1.0 - e2 * s2), n


def track_errors(
    solutions: Sequence[Solution], truth: dict[str, Any] | str | os.PathLike[str]
) -> dict[str, Any] | None:
    """Per solution with a position, inside the truth's time span: ``t``, north/east and
    horizontal error (m) of the track vs the truth interpolated at the solution's time,
    and the depth error. None when no solution overlaps the truth."""
    import numpy as np

    tr = truth if isinstance(truth, dict) else load_truth(truth)
    tt = tr["t_unix"]
    sols = [
        s
        for s in solutions
        if s.lat_deg is not None and s.lon_deg is not None and tt[0] <= s.t_valid <= tt[-1]
    ]
    if not sols:
        return None
    t = np.array([s.t_valid for s in sols])
    lat = np.array([s.lat_deg for s in sols], dtype=float)
    lon = np.array([s.lon_deg for s in sols], dtype=float)
    lat_t = np.interp(t, tt, tr["lat_deg"])
    lon_t = np.interp(t, tt, tr["lon_deg"])
    m, n = _radii(np.radians(lat_t))
    dn = np.radians(lat - lat_t) * m
    de = np.radians(lon - lon_t) * n * np.cos(np.radians(lat_t))
    depth = np.array([np.nan if s.depth_m is None else s.depth_m for s in sols], dtype=float)
    dd = depth - np.interp(t, tt, tr["depth_m"]) if "depth_m" in tr else depth * np.nan
    return {"t": t, "north_m": dn, "east_m": de, "horizontal_m": np.hypot(dn, de), "depth_m": dd}


def horizontal_errors(
    solutions: Sequence[Solution], truth: dict[str, Any] | str | os.PathLike[str]
) -> tuple[float, float, int] | None:
    """(RMS, max, count) of the horizontal error (m) of a track vs the truth."""
    import numpy as np

    e = track_errors(solutions, truth)
    if e is None:
        return None
    h = e["horizontal_m"]
    return float(np.sqrt(np.mean(h**2))), float(np.max(h)), len(h)


def solution_from_json(doc: dict[str, Any]) -> Solution:
    """A :class:`Solution` back from a JSON solution datagram (docs/json-output.md)."""
    vn, ve, vd = doc.get("vel_north_mps"), doc.get("vel_east_mps"), doc.get("vel_down_mps")
    vel = None if vn is None or ve is None or vd is None else (float(vn), float(ve), float(vd))
    return Solution(
        t_valid=float(doc["t_valid_unix"] or 0.0),
        lat_deg=doc.get("lat_deg"),
        lon_deg=doc.get("lon_deg"),
        depth_m=doc.get("depth_m"),
        height_ellipsoid_m=doc.get("height_ellipsoid_m"),
        sigma_north_m=doc.get("sigma_north_m"),
        sigma_east_m=doc.get("sigma_east_m"),
        sigma_down_m=doc.get("sigma_down_m"),
        roll_deg=doc.get("roll_deg"),
        pitch_deg=doc.get("pitch_deg"),
        heading_deg=doc.get("heading_deg"),
        vel_ned_mps=vel,
        geoid_sep_m=doc.get("geoid_sep_m"),
        mode=str(doc.get("mode", "no_fix")),
    )
