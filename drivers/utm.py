"""UTM (WGS-84) <-> geodetic, through pyproj (PROJ's exact transverse Mercator).

USBLs that report grid coordinates (Kongsberg $PSIMSSB ``U,N``/``U,E``, Sonardyne
$PSONALL) send eastings and northings without the zone: the zone and hemisphere are the
decoder's options, as the operator set them on the USBL. pyproj is imported, and a
transformer built, on first use only (a Transformer per zone, cached).
"""

from __future__ import annotations

from functools import cache
from typing import Any


def check_zone(zone: int, hemisphere: str) -> None:
    """ValueError unless ``zone`` is 1..60 and ``hemisphere`` is ``N`` or ``S``."""
    if isinstance(zone, bool) or not isinstance(zone, int) or not 1 <= zone <= 60:
        raise ValueError(f"utm_zone must be an integer 1..60, got {zone!r}")
    if hemisphere not in ("N", "S"):
        raise ValueError(f"utm_hemisphere must be 'N' or 'S', got {hemisphere!r}")


def check_option(zone: int | None, hemisphere: str) -> None:
    """A decoder's ``utm_zone`` (None: not set) and ``utm_hemisphere``, checked."""
    if zone is not None:
        check_zone(zone, hemisphere)
    elif hemisphere not in ("N", "S"):
        raise ValueError(f"utm_hemisphere must be 'N' or 'S', got {hemisphere!r}")


def epsg(zone: int, hemisphere: str) -> int:
    """The EPSG code of WGS 84 / UTM zone ``zone`` ``hemisphere`` (326zz north, 327zz south)."""
    check_zone(zone, hemisphere)
    return (32600 if hemisphere == "N" else 32700) + zone


@cache
def _transformers(zone: int, hemisphere: str) -> tuple[Any, Any, type[Exception]]:
    from pyproj import Transformer
    from pyproj.exceptions import ProjError

    code = epsg(zone, hemisphere)
    fwd = Transformer.from_crs(4326, code, always_xy=True)
    inv = Transformer.from_crs(code, 4326, always_xy=True)
    return fwd, inv, ProjError


def to_geodetic(easting_m: float, northing_m: float, zone: int, hemisphere: str) -> tuple[
    float, float
]:
    """(lat_deg, lon_deg) of a UTM point. ValueError outside the grid's range (easting
    0..1,000 km, northing 0..10,000 km) or where PROJ finds no position."""
    if not (0.0 < easting_m < 1e6 and 0.0 <= northing_m <= 1e7):
        raise ValueError(f"UTM {easting_m}, {northing_m} is outside the grid")
    _fwd, inv, proj_error = _transformers(zone, hemisphere)
    try:
        lon, lat = inv.transform(easting_m, northing_m, errcheck=True)
    except proj_error as exc:
        raise ValueError(f"UTM {easting_m}, {northing_m}: {exc}") from None
    if not (abs(lat) <= 90.0 and abs(lon) <= 180.0):  # also rejects NaN / inf
        raise ValueError(f"UTM {easting_m}, {northing_m} is no position on the Earth")
    return float(lat), float(lon)


def from_geodetic(lat_deg: float, lon_deg: float, zone: int, hemisphere: str) -> tuple[
    float, float
]:
    """(easting_m, northing_m) of a geodetic point in the given zone."""
    fwd, _inv, proj_error = _transformers(zone, hemisphere)
    try:
        e, n = fwd.transform(lon_deg, lat_deg, errcheck=True)
    except proj_error as exc:
        raise ValueError(f"{lat_deg}, {lon_deg} in UTM {zone}{hemisphere}: {exc}") from None
    return float(e), float(n)


def zone_of(lon_deg: float) -> int:
    """The standard UTM zone of a longitude (no Norway/Svalbard exceptions)."""
    return int((lon_deg + 180.0) // 6.0) % 60 + 1


__all__ = ["check_option", "check_zone", "epsg", "from_geodetic", "to_geodetic", "zone_of"]
