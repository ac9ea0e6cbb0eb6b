"""Scenario files (YAML): load, validate (errors name the file and the key path), expand
the legs into the truth's ramps, and run: truth -> sensors -> encoders -> capture.

The schema is documented in ``docs/simulator.md``; the sensor sections map one to one onto
the config dataclasses of :mod:`navd.simulate.sensors` (unknown keys are errors).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import re
import types
import typing
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from drivers.messages import DvlVelocity, GnssFix, GnssVelocity, Message, UsblFix
from navd.capture import CaptureWriter, Manifest, PortInfo, utc_iso, write_manifest
from navd.config import Config, FilterConfig, Mounting, PortConfig, SerialSettings, VehicleConfig
from navd.errors import ConfigError
from navd.recorder import manifest_port, navigation_block
from navd.simulate import sensors as S
from navd.simulate.truth import (
    RAMP_PEAK,
    Profile,
    Seabed,
    ShipModel,
    Truth,
    build_truth,
    dcm_to_euler,
    ramp_for,
    smootherstep,
    write_truth_csv,
)

SENSOR_TYPES: dict[str, type] = {
    "ahrs": S.AhrsConfig,
    "dvl": S.DvlConfig,
    "depth": S.DepthConfig,
    "gps": S.GpsConfig,
    "usbl": S.UsblConfig,
    "gnss": S.GnssConfig,
}
SIMULATORS: dict[str, Callable[..., S.SensorOutput]] = {
    "ahrs": S.simulate_ahrs,
    "dvl": S.simulate_dvl,
    "depth": S.simulate_depth,
    "gps": S.simulate_gps,
    "usbl": S.simulate_usbl,
    "gnss": S.simulate_gnss,
}


# --------------------------------------------------------------------------- schema


@dataclass
class VehicleMotion:
    """Start state, default rate limits and attitude shaping of the vehicle."""

    depth_m: float = 0.0
    heading_deg: float = 0.0
    speed_mps: float = 0.0
    turn_rate_dps: float = 3.0
    accel_mps2: float = 0.05
    vertical_speed_mps: float = 0.5
    pitch_from_path: float = 0.0
    max_pitch_deg: float = 20.0
    roll_in_turn: float = 0.0
    roll_amp_deg: float = 1.0
    roll_period_s: float = 8.0
    pitch_amp_deg: float = 0.5
    pitch_period_s: float = 11.0
    kind: str = "underwater"
    """``underwater`` or ``surface`` (a boat, an ASV: its depth is the sea surface's
    heave, ``heave_amp_m`` sin(2 pi t / ``heave_period_s``); no leg may set a depth)."""
    heave_amp_m: float = 0.0
    heave_period_s: float = 6.0


VEHICLE_KINDS = ("underwater", "surface")


@dataclass
class Leg:
    """One leg: from its start, the vehicle turns to ``heading_deg`` (shortest way, or
    ``turn: left/right``) at ``turn_rate_dps`` peak, changes speed at ``accel_mps2`` peak
    and depth (``depth_m``, or ``altitude_m`` above the mean seabed) at
    ``vertical_speed_mps`` peak; unset targets keep their value."""

    duration_s: float
    heading_deg: float | None = None
    turn: str = "short"
    turn_rate_dps: float | None = None
    speed_mps: float | None = None
    accel_mps2: float | None = None
    depth_m: float | None = None
    altitude_m: float | None = None
    vertical_speed_mps: float | None = None


@dataclass
class SurveyBlock:
    """A lawnmower: ``lines`` lines of ``line_length_m`` at ``heading_deg``, joined by
    180-degree turns whose diameter is ``spacing_m`` (the first turn to ``side``)."""

    lines: int
    line_length_m: float
    spacing_m: float
    heading_deg: float
    speed_mps: float
    side: str = "right"
    depth_m: float | None = None
    altitude_m: float | None = None
    vertical_speed_mps: float | None = None


@dataclass
class TruthOutput:
    rate_hz: float = 100.0
    decimation: int = 1


@dataclass
class Scenario:
    """A validated scenario."""

    name: str
    seed: int
    start_utc: str
    lat_deg: float
    lon_deg: float
    geoid_sep_m: float
    vehicle: VehicleMotion
    legs: list[Leg]
    seabed: Seabed
    ship: ShipModel
    sensors: dict[str, Any]
    truth: TruthOutput = field(default_factory=TruthOutput)
    description: str = ""
    source_text: str = ""
    source_file: str = "<scenario>"
    perfect: bool = False
    """Every sensor's noise and bias off (:func:`perfect`, ``navd simulate --perfect``)."""

    @property
    def t0_unix(self) -> float:
        return parse_utc(self.start_utc)

    @property
    def duration_s(self) -> float:
        return float(sum(leg.duration_s for leg in self.legs))


def parse_utc(s: str) -> float:
    """ISO-8601 UTC (``2024-06-01T12:00:00Z``) -> UNIX seconds."""
    d = dt.datetime.fromisoformat(str(s).replace("Z", "+00:00"))
    if d.tzinfo is None:
        d = d.replace(tzinfo=dt.UTC)
    return d.timestamp()


# --------------------------------------------------------------------------- validation


class _Ctx:
    def __init__(self, file: str) -> None:
        self.file = file

    def err(self, key: str, problem: str) -> ConfigError:
        return ConfigError(self.file, key, problem)


def _num(ctx: _Ctx, key: str, v: Any, kind: type) -> Any:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ctx.err(key, f"expected a number, got {v!r}")
    if kind is int:
        if isinstance(v, float) and not v.is_integer():
            raise ctx.err(key, f"expected an integer, got {v!r}")
        return int(v)
    if not math.isfinite(float(v)):
        raise ctx.err(key, f"expected a finite number, got {v!r}")
    return float(v)


_VEC3 = ("lever_arm_m", "mount_rpy_deg", "misalignment_rpy_deg", "gyro_bias_radps")


def _coerce(ctx: _Ctx, key: str, hint: Any, v: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(ctx, key, inner[0], v)
    if hint is float or hint is int:
        return _num(ctx, key, v, hint)
    if hint is bool:
        if not isinstance(v, bool):
            raise ctx.err(key, f"expected true or false, got {v!r}")
        return v
    if hint is str:
        if not isinstance(v, str):
            raise ctx.err(key, f"expected a string, got {v!r}")
        return v
    if origin is dict:
        if not isinstance(v, dict):
            raise ctx.err(key, f"expected a mapping, got {v!r}")
        return dict(v)
    if origin is list:
        if not isinstance(v, list):
            raise ctx.err(key, f"expected a list, got {v!r}")
        (item,) = args
        out = [_coerce(ctx, f"{key}[{i}]", item, x) for i, x in enumerate(v)]
        if key.endswith(_VEC3) and len(out) != 3:
            raise ctx.err(key, f"expected 3 numbers [x, y, z], got {len(out)}")
        if typing.get_origin(item) is list:  # intervals [t0, t1]
            for i, iv in enumerate(out):
                if len(iv) != 2 or iv[0] > iv[1]:
                    raise ctx.err(f"{key}[{i}]", f"expected an interval [t0, t1] with t0 <= t1,"
                                  f" got {iv!r}")
        return out
    if dataclasses.is_dataclass(hint):
        return build(ctx, key, typing.cast(type, hint), v)
    raise ctx.err(key, f"unsupported type {hint!r}")  # pragma: no cover - schema bug


def build(ctx: _Ctx, key: str, cls: type, doc: Any) -> Any:
    """Instantiate dataclass ``cls`` from mapping ``doc``; unknown or mistyped keys and
    missing required keys raise :class:`ConfigError` naming ``key.field``."""
    if doc is None:
        doc = {}
    if not isinstance(doc, dict):
        raise ctx.err(key, f"expected a mapping, got {doc!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    for k in doc:
        if k not in fields:
            raise ctx.err(f"{key}.{k}" if key else str(k),
                          f"unknown key; valid keys: {', '.join(sorted(fields))}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        sub = f"{key}.{name}" if key else name
        if name in doc:
            kwargs[name] = _coerce(ctx, sub, hints[name], doc[name])
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ctx.err(sub, "required")
    return cls(**kwargs)


def _positive(ctx: _Ctx, key: str, v: float | None, allow_zero: bool = False) -> None:
    if v is None:
        return
    if v < 0 or (v == 0 and not allow_zero):
        raise ctx.err(key, f"must be {'>= 0' if allow_zero else '> 0'}, got {v!r}")


_TOP_KEYS = ("name", "description", "seed", "start_utc", "origin", "geoid_sep_m", "vehicle",
             "legs", "seabed", "ship", "sensors", "truth")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc}") from exc
    return parse_scenario(text, str(p))


def parse_scenario(text: str, file: str = "<scenario>") -> Scenario:
    """Validate scenario YAML ``text``."""
    ctx = _Ctx(file)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(file, "", f"not valid YAML: {exc}") from exc
    if not isinstance(doc, dict):
        raise ctx.err("", "a scenario is a mapping at the top level")
    for k in doc:
        if k not in _TOP_KEYS:
            raise ctx.err(str(k), f"unknown key; valid keys: {', '.join(_TOP_KEYS)}")
    for k in ("name", "start_utc", "origin", "legs"):
        if k not in doc:
            raise ctx.err(k, "required")
    name = doc["name"]
    if not isinstance(name, str) or not name:
        raise ctx.err("name", f"expected a non-empty string, got {name!r}")
    seed = _num(ctx, "seed", doc.get("seed", 0), int)
    start = doc["start_utc"]
    if isinstance(start, dt.datetime):
        start = start.replace(tzinfo=start.tzinfo or dt.UTC).isoformat().replace("+00:00", "Z")
    if not isinstance(start, str):
        raise ctx.err("start_utc", f"expected an ISO-8601 UTC time, got {start!r}")
    try:
        parse_utc(start)
    except ValueError:
        raise ctx.err("start_utc", f"not an ISO-8601 time: {start!r}") from None
    origin = doc["origin"]
    if not isinstance(origin, dict) or set(origin) != {"lat_deg", "lon_deg"}:
        raise ctx.err("origin", "expected {lat_deg: ..., lon_deg: ...}")
    lat = _num(ctx, "origin.lat_deg", origin["lat_deg"], float)
    lon = _num(ctx, "origin.lon_deg", origin["lon_deg"], float)
    if not -89.0 <= lat <= 89.0:
        raise ctx.err("origin.lat_deg", f"must be within -89..89, got {lat}")
    if not -180.0 <= lon <= 180.0:
        raise ctx.err("origin.lon_deg", f"must be within -180..180, got {lon}")
    geoid = _num(ctx, "geoid_sep_m", doc.get("geoid_sep_m", 0.0), float)
    vehicle = build(ctx, "vehicle", VehicleMotion, doc.get("vehicle"))
    if vehicle.kind not in VEHICLE_KINDS:
        raise ctx.err("vehicle.kind", f"must be {' or '.join(VEHICLE_KINDS)}, got "
                      f"{vehicle.kind!r}")
    _positive(ctx, "vehicle.heave_period_s", vehicle.heave_period_s)
    _positive(ctx, "vehicle.heave_amp_m", vehicle.heave_amp_m, allow_zero=True)
    if vehicle.kind == "surface" and vehicle.depth_m != 0.0:
        raise ctx.err("vehicle.depth_m", "a surface vehicle starts at the surface (0)")
    seabed = build(ctx, "seabed", Seabed, doc.get("seabed"))
    ship = build(ctx, "ship", ShipModel, doc.get("ship"))
    if ship.mode not in ("follow", "station"):
        raise ctx.err("ship.mode", f"must be follow or station, got {ship.mode!r}")
    truth = build(ctx, "truth", TruthOutput, doc.get("truth"))
    if truth.rate_hz <= 0 or truth.decimation < 1:
        raise ctx.err("truth", "rate_hz must be > 0 and decimation >= 1")
    legs = _parse_legs(ctx, doc["legs"], vehicle, seabed)
    sensors_doc = doc.get("sensors") or {}
    if not isinstance(sensors_doc, dict):
        raise ctx.err("sensors", "expected a mapping of sensor name -> settings")
    sensors: dict[str, Any] = {}
    for sname, sdoc in sensors_doc.items():
        if sname not in SENSOR_TYPES:
            raise ctx.err(f"sensors.{sname}",
                          f"unknown sensor; valid: {', '.join(SENSOR_TYPES)}")
        cfg = build(ctx, f"sensors.{sname}", SENSOR_TYPES[sname], sdoc)
        _check_sensor(ctx, f"sensors.{sname}", cfg, truth.rate_hz)
        if isinstance(cfg, S.UsblConfig) and cfg.driver == "kongsberg":
            from drivers.utm import zone_of

            cfg.utm_zone = cfg.utm_zone or zone_of(lon)  # the APOS set for the work site
            cfg.utm_hemisphere = cfg.utm_hemisphere or ("N" if lat >= 0 else "S")
        sensors[sname] = cfg
    dvl = sensors.get("dvl")
    if dvl is not None and dvl.enabled and dvl.magnetic:
        from navd.simulate.magnetic import model_name

        try:
            model_name(parse_utc(start))
        except ValueError as exc:
            raise ctx.err("sensors.dvl.magnetic", f"start_utc {start}: {exc}") from None
    gnss = sensors.get("gnss")
    if gnss is not None and gnss.enabled and gnss.embed == "pd0" and (
            dvl is None or not dvl.enabled or dvl.driver != "rdi_pd0"):
        raise ctx.err("sensors.gnss.embed", "pd0: needs an enabled rdi_pd0 DVL to carry it")
    ports = [c.port for c in sensors.values() if c.enabled
             and not (isinstance(c, S.GnssConfig) and c.embed == "pd0")]
    if len(set(ports)) != len(ports):
        raise ctx.err("sensors", f"two sensors share a port name: {ports}")
    return Scenario(
        name=name, seed=seed, start_utc=start, lat_deg=lat, lon_deg=lon, geoid_sep_m=geoid,
        vehicle=vehicle, legs=legs, seabed=seabed, ship=ship, sensors=sensors, truth=truth,
        description=str(doc.get("description", "")), source_text=text, source_file=file,
    )


def _check_sensor(ctx: _Ctx, key: str, cfg: Any, truth_rate: float) -> None:
    rate = getattr(cfg, "rate_hz", None)
    if rate is not None:
        _positive(ctx, f"{key}.rate_hz", rate)
        step = truth_rate / rate
        if abs(step - round(step)) > 1e-9:
            raise ctx.err(f"{key}.rate_hz", f"must divide the truth rate {truth_rate} Hz")
    for name in ("latency_s", "noise_mps", "noise_m", "noise_fraction", "noise_floor_m",
                 "processing_s", "dropout_fraction", "outlier_fraction"):
        if hasattr(cfg, name):
            _positive(ctx, f"{key}.{name}", getattr(cfg, name), allow_zero=True)
    for name in ("outlier_fraction", "dropout_fraction"):
        if hasattr(cfg, name) and getattr(cfg, name) > 1:
            raise ctx.err(f"{key}.{name}", "is a fraction in 0..1")
    for i, st in enumerate(getattr(cfg, "noise_schedule", [])):
        if st.from_s > st.until_s or not st.factor > 0:
            raise ctx.err(f"{key}.noise_schedule[{i}]",
                          "expected from_s <= until_s and a factor > 0")
    if hasattr(cfg, "interval_s"):
        _positive(ctx, f"{key}.interval_s", cfg.interval_s)
    if hasattr(cfg, "sound_speed_mps"):
        _positive(ctx, f"{key}.sound_speed_mps", cfg.sound_speed_mps)
    ser = cfg.serial
    _positive(ctx, f"{key}.serial.baud", ser.baud)
    _positive(ctx, f"{key}.serial.read_interval_s", ser.read_interval_s)
    _positive(ctx, f"{key}.serial.max_read_bytes", ser.max_read_bytes)
    if isinstance(cfg, S.DvlConfig):
        if cfg.driver not in S.DVL_FRAMES:
            raise ctx.err(f"{key}.driver", f"must be one of {', '.join(S.DVL_FRAMES)}")
        frames = S.DVL_FRAMES[cfg.driver]
        if cfg.frame is not None and cfg.frame not in frames:
            raise ctx.err(f"{key}.frame",
                          f"must be {' or '.join(frames)} for {cfg.driver}, got {cfg.frame!r}")
        if cfg.water_track and cfg.driver != "rdi_pd0":
            raise ctx.err(f"{key}.water_track", f"the {cfg.driver} simulation has no water track")
        _check_dvl(ctx, key, cfg)
    if isinstance(cfg, S.GnssConfig):
        bad = sorted({x.upper() for x in cfg.sentences} - set(S.GNSS_SENTENCES))
        if bad or not cfg.sentences:
            raise ctx.err(f"{key}.sentences", f"unsupported {bad}; use "
                          f"{', '.join(S.GNSS_SENTENCES)}")
        if cfg.embed not in S.GNSS_EMBEDS:
            raise ctx.err(f"{key}.embed", f"must be one of {', '.join(S.GNSS_EMBEDS)}")
        if cfg.embed == "pd0" and {x.upper() for x in cfg.sentences} - {"GGA", "VTG"}:
            raise ctx.err(f"{key}.sentences", "a PD0 (WinRiver) carries only GGA and VTG")
        _positive(ctx, f"{key}.reacquire_s", cfg.reacquire_s, allow_zero=True)
        _positive(ctx, f"{key}.gst_scale", cfg.gst_scale)
    if isinstance(cfg, S.AhrsConfig) and cfg.frame not in ("ENU", "NED", "NWU"):
        raise ctx.err(f"{key}.frame", f"must be ENU, NED or NWU, got {cfg.frame!r}")
    if isinstance(cfg, S.AhrsConfig) and cfg.driver not in S.AHRS_DRIVERS:
        raise ctx.err(f"{key}.driver", f"must be one of {', '.join(S.AHRS_DRIVERS)}")
    if isinstance(cfg, S.UsblConfig):
        _check_usbl(ctx, key, cfg)
    if isinstance(cfg, S.DepthConfig):
        if cfg.driver not in DEPTH_DRIVERS:
            raise ctx.err(f"{key}.driver", f"must be one of {', '.join(DEPTH_DRIVERS)}")
        if cfg.format not in ("pvips2", "valeport_csv"):
            raise ctx.err(f"{key}.format", "must be pvips2 or valeport_csv")
        if cfg.driver == "valeport" and cfg.format == "valeport_csv" and cfg.unit not in (
                "dbar", "m"):
            raise ctx.err(f"{key}.unit", "a valeport_csv sensor here outputs dbar or m")


DEPTH_DRIVERS = ("paroscientific", "valeport", "mavlink")


def _check_dvl(ctx: _Ctx, key: str, cfg: S.DvlConfig) -> None:
    """The PD0-only settings and the recording window."""
    if cfg.depth_source not in S.DVL_DEPTH_SOURCES:
        raise ctx.err(f"{key}.depth_source", f"must be one of {', '.join(S.DVL_DEPTH_SOURCES)}")
    pd0_only = {"magnetic": False, "ea_deg": 0.0, "eb_deg": 0.0, "depth_source": "truth",
                "rtc_timezone_h": 0.0}
    if cfg.driver != "rdi_pd0":
        for name, default in pd0_only.items():
            if getattr(cfg, name) != default:
                raise ctx.err(f"{key}.{name}", f"a PD0 setting; the {cfg.driver} simulation "
                              "has no such field")
    if cfg.active_until_s is not None and cfg.active_until_s < cfg.active_from_s:
        raise ctx.err(f"{key}.active_until_s", "before active_from_s")
    if not -14.0 <= cfg.rtc_timezone_h <= 14.0:
        raise ctx.err(f"{key}.rtc_timezone_h", f"a time zone is within -14..14 h, got "
                      f"{cfg.rtc_timezone_h}")


def _check_usbl(ctx: _Ctx, key: str, cfg: S.UsblConfig) -> None:
    from drivers.kongsberg import COORDINATES

    if cfg.driver not in S.USBL_DRIVERS:
        raise ctx.err(f"{key}.driver", f"must be one of {', '.join(S.USBL_DRIVERS)}")
    if cfg.coordinates not in COORDINATES:
        raise ctx.err(f"{key}.coordinates", f"must be one of {', '.join(COORDINATES)}")
    if cfg.utm_zone is not None and not 1 <= cfg.utm_zone <= 60:
        raise ctx.err(f"{key}.utm_zone", f"must be 1..60, got {cfg.utm_zone}")
    if cfg.utm_hemisphere not in (None, "N", "S"):
        raise ctx.err(f"{key}.utm_hemisphere", f"must be N or S, got {cfg.utm_hemisphere!r}")
    if cfg.driver == "kongsberg" and cfg.ship_lines:
        raise ctx.err(f"{key}.ship_lines", "a Kongsberg HiPAP sends no ship lines")


def _turn_integral() -> float:
    """I = integral_0^1 sin(pi S(x)) dx: a smootherstep 180-degree turn of duration tau at
    speed V moves the vehicle V tau I sideways."""
    x = (np.arange(20000) + 0.5) / 20000
    s, _, _ = smootherstep(x)
    return float(np.mean(np.sin(math.pi * s)))


def _parse_legs(ctx: _Ctx, doc: Any, vehicle: VehicleMotion, seabed: Seabed) -> list[Leg]:
    if not isinstance(doc, list) or not doc:
        raise ctx.err("legs", "expected a non-empty list of legs")
    legs: list[Leg] = []
    turn_i = _turn_integral()
    for i, item in enumerate(doc):
        key = f"legs[{i}]"
        if isinstance(item, dict) and set(item) == {"survey"}:
            sv = build(ctx, f"{key}.survey", SurveyBlock, item["survey"])
            for nm in ("lines", "line_length_m", "spacing_m", "speed_mps"):
                _positive(ctx, f"{key}.survey.{nm}", getattr(sv, nm))
            if vehicle.kind == "surface" and (sv.depth_m is not None
                                              or sv.altitude_m is not None):
                raise ctx.err(f"{key}.survey", "a surface vehicle stays at the surface: no "
                              "depth_m / altitude_m")
            if sv.side not in ("left", "right"):
                raise ctx.err(f"{key}.survey.side", f"must be left or right, got {sv.side!r}")
            line_t = sv.line_length_m / sv.speed_mps
            tau = sv.spacing_m / (sv.speed_mps * turn_i)
            rate = math.degrees(RAMP_PEAK * math.pi / tau)
            sign = 1 if sv.side == "right" else -1
            legs.append(Leg(duration_s=line_t, heading_deg=sv.heading_deg, speed_mps=sv.speed_mps,
                            depth_m=sv.depth_m, altitude_m=sv.altitude_m,
                            vertical_speed_mps=sv.vertical_speed_mps))
            for j in range(1, sv.lines):
                legs.append(Leg(duration_s=tau + line_t,
                                heading_deg=(sv.heading_deg + 180.0 * (j % 2)) % 360.0,
                                turn="right" if (sign > 0) == (j % 2 == 1) else "left",
                                turn_rate_dps=rate))
            continue
        leg = build(ctx, key, Leg, item)
        _positive(ctx, f"{key}.duration_s", leg.duration_s)
        for nm in ("turn_rate_dps", "accel_mps2", "vertical_speed_mps"):
            _positive(ctx, f"{key}.{nm}", getattr(leg, nm))
        _positive(ctx, f"{key}.speed_mps", leg.speed_mps, allow_zero=True)
        if leg.turn not in ("short", "left", "right"):
            raise ctx.err(f"{key}.turn", f"must be short, left or right, got {leg.turn!r}")
        if leg.depth_m is not None and leg.altitude_m is not None:
            raise ctx.err(key, "give depth_m or altitude_m, not both")
        if leg.altitude_m is not None and seabed.depth_m - leg.altitude_m < 0:
            raise ctx.err(f"{key}.altitude_m", "puts the vehicle above the sea surface")
        if vehicle.kind == "surface" and (leg.depth_m is not None or leg.altitude_m is not None):
            raise ctx.err(key, "a surface vehicle stays at the surface: no depth_m / altitude_m")
        legs.append(leg)
    return legs


def build_profile(scn: Scenario) -> Profile:
    """Expand the legs into the truth's heading, speed and depth ramps."""
    v = scn.vehicle
    prof = Profile(
        lat0_deg=scn.lat_deg, lon0_deg=scn.lon_deg, geoid_sep_m=scn.geoid_sep_m,
        heading0_deg=v.heading_deg, speed0_mps=v.speed_mps, depth0_m=v.depth_m,
        duration_s=scn.duration_s, pitch_from_path=v.pitch_from_path,
        max_pitch_deg=v.max_pitch_deg, roll_in_turn=v.roll_in_turn, roll_amp_deg=v.roll_amp_deg,
        roll_period_s=v.roll_period_s, pitch_amp_deg=v.pitch_amp_deg,
        pitch_period_s=v.pitch_period_s, heave_amp_m=v.heave_amp_m,
        heave_period_s=v.heave_period_s,
    )
    heading, speed, depth = v.heading_deg, v.speed_mps, v.depth_m
    t = 0.0
    for leg in scn.legs:
        if leg.heading_deg is not None:
            d = (leg.heading_deg - heading) % 360.0
            if leg.turn == "short":
                d = d - 360.0 if d > 180.0 else d
            elif leg.turn == "left":
                d = d - 360.0 if d > 0 else d
            rate = leg.turn_rate_dps or v.turn_rate_dps
            prof.heading_ramps.append(ramp_for(t, math.radians(d), math.radians(rate)))
            heading += d
        if leg.speed_mps is not None:
            prof.speed_ramps.append(ramp_for(t, leg.speed_mps - speed, leg.accel_mps2
                                             or v.accel_mps2))
            speed = leg.speed_mps
        target = leg.depth_m
        if leg.altitude_m is not None:
            target = scn.seabed.depth_m - leg.altitude_m
        if target is not None:
            prof.depth_ramps.append(ramp_for(t, target - depth, leg.vertical_speed_mps
                                             or v.vertical_speed_mps))
            depth = target
        t += leg.duration_s
    return prof


#: ``--perfect``: every noise source and bias of every sensor off, by field name, so a sensor
#: model added later is covered when it follows the naming convention (``*noise*``,
#: ``*bias*``, ``*drift*``, ``*random_walk*``, ``clock_offset_s``, ``*_fraction`` of
#: outliers/dropouts, ``scale_factor``). Latencies, the acoustic delay, the current, the
#: lock-loss and dropout intervals are physics or schedule, not noise: they stay.
_PERFECT_RULES: tuple[tuple[str, Any], ...] = (
    (r"noise", 0.0),
    (r"bias", 0.0),
    (r"drift", 0.0),
    (r"random_walk", 0.0),
    (r"^clock_offset_s$", 0.0),
    (r"^(outlier|dropout)_fraction$", 0.0),
    (r"^scale_factor$", 1.0),
)


def perfect(scn: Scenario) -> Scenario:
    """``scn`` with perfect sensors (:data:`_PERFECT_RULES`): exact fixes, exact attitude,
    velocity and depth. What remains is the serial line's read quantisation of ``t_rx``
    (half a read interval, <= 8 ms) on sensors without their own clock."""
    sensors: dict[str, Any] = {}
    for name, cfg in scn.sensors.items():
        changes: dict[str, Any] = {}
        for f in dataclasses.fields(cfg):
            for pattern, value in _PERFECT_RULES:
                if re.search(pattern, f.name):
                    old = getattr(cfg, f.name)
                    if isinstance(old, list):
                        if all(isinstance(v, (int, float)) for v in old):  # a vector
                            changes[f.name] = [value] * len(old)
                    elif isinstance(old, (int, float)) and not isinstance(old, bool):
                        changes[f.name] = value
                    break
        sensors[name] = dataclasses.replace(cfg, **changes)
    return dataclasses.replace(scn, sensors=sensors, perfect=True)


def make_truth(scn: Scenario) -> Truth:
    return build_truth(build_profile(scn), scn.t0_unix, scn.seabed, scn.ship, scn.truth.rate_hz)


# --------------------------------------------------------------------------- encoders


def _enc_xsens(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    from drivers import xsens

    outputs = ["PacketCounter", "SampleTimeFine", "EulerAngles", "Acceleration", "RateOfTurn"]
    if cfg.utc_time:
        outputs.insert(2, "UtcTime")
    frame = cfg.frame

    def enc(msgs: tuple[Message, ...]) -> bytes:
        return xsens.encode(msgs[0], frame=frame, outputs=outputs)  # type: ignore[arg-type]

    return enc


def _enc_pd0(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    """PD0 ensembles: leaders (EA, EB and EZ's heading bit from the ensemble), bottom track with
    the water track in its reference layer, and the vehicle GNSS sentences received since
    the previous ensemble as WinRiver II 0x2022 blocks (``gnss.embed: pd0``; delta time =
    the ensemble's arrival minus the sentence's)."""
    from drivers import rdi_pd0
    from drivers.rdi_pd0_nmea import winriver_section

    def enc(msgs: tuple[Message, ...]) -> bytes:
        ens, bt = msgs[0], msgs[1]
        water = None
        blocks = []
        for m in msgs[2:]:
            if isinstance(m, DvlVelocity):
                water = m
            else:
                blocks.append(winriver_section(m, round(ens.t_rx - m.t_rx, 6)))
        return rdi_pd0.encode_ensemble(ens, bt, water=water,  # type: ignore[arg-type]
                                       extra_sections=blocks)

    return enc


def _enc_nortek(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    from drivers import nortek

    def enc(msgs: tuple[Message, ...]) -> bytes:
        return nortek.encode(msgs[1], msgs[0], serial_number=100996)  # type: ignore[arg-type]

    return enc


def _enc_waterlinked(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    from drivers import waterlinked

    period_ms = 1000.0 / cfg.rate_hz

    def enc(msgs: tuple[Message, ...]) -> bytes:
        return waterlinked.encode(msgs[0], "wrz", time_ms=period_ms)

    return enc


def _enc_nmea(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    from drivers import nmea

    def enc(msgs: tuple[Message, ...]) -> bytes:
        m = msgs[0]
        if isinstance(m, UsblFix):  # a topside USBL's fix of the vehicle as a GGA
            return nmea.encode(GnssFix(m.t_rx, m.t_valid, m.lat_deg, m.lon_deg, quality=1,
                                       num_sats=10, hdop=1.0, talker="GP"), latlon_decimals=6)
        if len(msgs) == 2:
            fix, vel = msgs
            assert isinstance(fix, GnssFix) and isinstance(vel, GnssVelocity)
            return nmea.encode_rmc(fix, vel)
        return nmea.encode(msgs[0])

    return enc


def _enc_posidonia(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    from drivers import posidonia

    def enc(msgs: tuple[Message, ...]) -> bytes:
        return posidonia.encode(msgs[0])

    return enc


def _enc_kongsberg(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    from drivers import kongsberg

    axes = cfg.coordinates

    def enc(msgs: tuple[Message, ...]) -> bytes:
        return kongsberg.encode(msgs[0], coordinates=axes, utm_zone=cfg.utm_zone,
                                utm_hemisphere=cfg.utm_hemisphere or "N")

    return enc


def _enc_phins(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    from drivers import phins

    def enc(msgs: tuple[Message, ...]) -> bytes:
        return phins.encode(msgs[0])  # type: ignore[arg-type]

    return enc


def _enc_depth(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    from drivers import depth

    fn: Callable[..., bytes] = depth.encode
    if cfg.driver == "paroscientific":
        fmt, opts = "paroscientific", {"unit": cfg.unit}
    elif cfg.format == "valeport_csv":
        fmt, opts = "valeport_csv", {"unit": cfg.unit}
    else:
        fmt, opts = "pvips2", {}

    def enc(msgs: tuple[Message, ...]) -> bytes:
        return fn(msgs[0], fmt, **opts)

    return enc


def _enc_mavlink(cfg: Any) -> Callable[[tuple[Message, ...]], bytes]:
    """An autopilot's ATTITUDE (the AHRS) or SCALED_PRESSURE2 (the depth sensor), MAVLink
    2 from system 1 component 1, numbered in sequence."""
    from drivers import mavlink

    seq = [0]

    def enc(msgs: tuple[Message, ...]) -> bytes:
        seq[0] = (seq[0] + 1) % 256
        return mavlink.encode(msgs[0], seq=seq[0])

    return enc


ENCODERS: dict[str, Callable[[Any], Callable[[tuple[Message, ...]], bytes]]] = {
    "mavlink": _enc_mavlink,
    "xsens_mtdata2": _enc_xsens,
    "rdi_pd0": _enc_pd0,
    "nortek": _enc_nortek,
    "waterlinked": _enc_waterlinked,
    "nmea": _enc_nmea,
    "posidonia": _enc_posidonia,
    "kongsberg": _enc_kongsberg,
    "phins": _enc_phins,
    "paroscientific": _enc_depth,
    "valeport": _enc_depth,
}


# --------------------------------------------------------------------------- run


def sensor_rng(seed: int, name: str) -> np.random.Generator:
    """The sensor's own generator: adding or removing a sensor leaves the others' noise."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, zlib.crc32(
        name.encode())])))


def _deg3(values: Any) -> tuple[float, float, float]:
    """Three angles or lengths rounded to 1e-9 (a matrix round trip's noise off, -0 off)."""
    a, b, c = (round(float(v), 9) + 0.0 for v in values)
    return (a, b, c)


def true_mounting(sensor: str, cfg: Any) -> Mounting | None:
    """The mounting of a simulated sensor in navd's convention (``navd.config.Mounting``:
    sensor -> body rotation, lever arm in body axes), as a configuration would state it;
    None for the ship's GNSS (not on the vehicle)."""
    if sensor == "dvl":
        rot = (0.0, 0.0, 0.0)
        frame = S.dvl_frame(cfg)
        # ship and earth frames: a fixed permutation, then (Water Linked, whose vehicle
        # frame is the ship frame after its own mounting rotation) the residual rotation
        if frame == "instrument" or (frame == "ship" and cfg.driver == "waterlinked"):
            r_bi = S.dvl_body_from_instrument(cfg.mount_rpy_deg, cfg.driver)
            rot = _deg3(math.degrees(float(x)) for x in dcm_to_euler(r_bi))
        return Mounting(_deg3(cfg.lever_arm_m), rot)
    if sensor == "depth":
        return Mounting(_deg3(cfg.lever_arm_m))
    if sensor == "usbl":
        return Mounting(_deg3(cfg.transponder_lever_arm_m))
    if sensor == "ahrs":
        return Mounting(rotation_deg=_deg3(cfg.mount_rpy_deg))
    if sensor == "gnss":  # the vehicle's own antenna
        return Mounting(_deg3(cfg.antenna_lever_arm_m))
    return None


def vehicle_config(scn: Scenario, outputs: dict[str, S.SensorOutput]) -> Config:
    """The navd configuration of the simulated vehicle: each port's driver, options and
    latency as in the manifest, its true mounting, a timeout of 2.5 frame intervals (at
    least 2 s), the vehicle's beacon and geoid separation, the default filter."""
    ports: dict[str, PortConfig] = {}
    for sname, so in outputs.items():
        opts = dict(so.options)
        latency = float(opts.pop("latency_s", so.latency_s))
        interval = float(np.median(np.diff(so.t_tx))) if len(so.t_tx) > 1 else 1.0
        mounting = true_mounting(sname, scn.sensors[sname])
        ports[so.port] = PortConfig(
            url=f"sim:{so.port}", driver=so.driver, options=opts,
            serial=SerialSettings(baud=so.serial.baud), latency_s=latency,
            timeout_s=max(2.0, round(2.5 * interval, 1)),
            mounting=mounting if mounting is not None else Mounting(), name=so.port,
        )
    usbl = scn.sensors.get("usbl")
    vehicle = VehicleConfig(
        name=scn.name,
        kind="surface" if scn.vehicle.kind == "surface" else "underwater",
        usbl_beacon_id=int(usbl.beacon_id) if usbl is not None and usbl.enabled else None,
        geoid_sep_m=float(scn.geoid_sep_m),
    )
    return Config(ports=ports, vehicle=vehicle, filter=FilterConfig())


@dataclass
class RunResult:
    out_dir: Path
    truth: Truth
    outputs: dict[str, S.SensorOutput]
    ports: dict[str, dict[str, Any]]
    missing_encoders: dict[str, str]


def run_scenario(scn: Scenario, out_dir: str | Path, log: Callable[[str], None] | None = None,
                 plain: bool = False) -> RunResult:
    """Simulate ``scn`` into the capture directory ``out_dir``; ``plain``: also each port's
    bytes as a plain log ``<port>.log`` (what a logger without time stamps keeps)."""
    say = log or (lambda s: None)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    truth = make_truth(scn)
    say(f"truth: {len(truth)} samples, {scn.duration_s:.0f} s")
    t0_ns = round(scn.t0_unix * 1e9)
    ports: dict[str, PortInfo] = {}
    port_stats: dict[str, dict[str, Any]] = {}
    outputs: dict[str, S.SensorOutput] = {}
    missing: dict[str, str] = {}
    infos: dict[str, Any] = {}
    written: dict[str, S.SensorOutput] = {}
    rngs: dict[str, np.random.Generator] = {}
    for sname, cfg in scn.sensors.items():
        if not cfg.enabled:
            continue
        rngs[sname] = sensor_rng(scn.seed, sname)
        outputs[sname] = SIMULATORS[sname](truth, cfg, rngs[sname])
        infos[sname] = outputs[sname].info
    embedded = {n for n, c in scn.sensors.items() if n in outputs
                and isinstance(c, S.GnssConfig) and c.embed == "pd0"}
    for sname in embedded:  # WinRiver: the boat's GNSS inside the ADCP's ensembles
        outputs["dvl"] = S.embed_in_pd0(outputs["dvl"], outputs[sname])
    for sname, so in outputs.items():
        if sname in embedded:
            continue
        cfg = scn.sensors[sname]
        rng = rngs[sname]
        try:
            enc = ENCODERS[so.driver](cfg)
        except (ImportError, AttributeError) as exc:
            missing[sname] = f"{so.driver}: encoder unavailable ({exc})"
            say(f"{sname}: SKIPPED, {missing[sname]}")
            continue
        stream = bytearray()
        lengths = np.empty(len(so.t_tx), dtype=np.int64)
        nfr = 0
        for k, msgs in enumerate(so.frames()):
            b = enc(msgs)
            stream += b
            lengths[k] = len(b)
            nfr += 1
        if nfr != len(so.t_tx):
            raise RuntimeError(f"{sname}: {nfr} frames for {len(so.t_tx)} send times")
        phase = float(rng.uniform(0.0, cfg.serial.read_interval_s))
        ends, t_read, t_start = S.uart_chunks(lengths, so.t_tx, cfg.serial, phase)
        fname = f"{so.port}.navcap"
        path = out / fname
        if path.exists():
            path.unlink()
        view = memoryview(stream)
        t_ns = (t0_ns + np.rint(t_read * 1e9).astype(np.int64)).tolist()
        with CaptureWriter(path) as w:
            prev = 0
            for e, tn in zip(ends.tolist(), t_ns, strict=True):
                w.write(tn, view[prev:e].tobytes())
                prev = e
        if plain:
            (out / f"{so.port}.log").write_bytes(bytes(stream))
        declared = so.latency_s + 10.0 / cfg.serial.baud + cfg.serial.read_interval_s / 2
        if "latency_s" not in cfg.decoder_options:
            so.options["latency_s"] = round(declared, 6)
        written[sname] = so
        queue = float(np.max(t_start - so.t_tx)) if len(t_start) else 0.0
        port_stats[so.port] = {"sensor": sname, "frames": nfr, "bytes": len(stream),
                               "chunks": len(ends), "max_queue_delay_s": round(queue, 6),
                               "declared_latency_s": round(declared, 6)}
        so.info["uart_read_phase_s"] = round(phase, 9)
        say(f"{sname}: {nfr} frames, {len(stream)} bytes, {len(ends)} chunks -> {fname}")
    if not written:
        why = "; ".join(f"{k}: {v}" for k, v in missing.items()) or "no sensor enabled"
        raise ConfigError(scn.source_file, "sensors", f"no sensor produced any output ({why})")
    # the manifest carries the vehicle's true configuration (docs/capture-format.md), as a
    # capture recorded by `navd run` carries the daemon's: `navd replay` needs no -c
    vcfg = vehicle_config(scn, written)
    serial = {"bytesize": 8, "parity": "N", "stopbits": 1}
    for name, pc in vcfg.ports.items():
        ports[name] = manifest_port(name, pc, serial={"baud": pc.serial.baud, **serial})
    extra: dict[str, Any] = {"simulated": {"scenario": scn.name, "seed": scn.seed,
                                           "generator": "navd simulate"}}
    if scn.perfect:
        extra["simulated"]["perfect"] = True
    write_manifest(out, Manifest(start_utc=utc_iso(scn.t0_unix), ports=ports, extra=extra,
                                 navigation=navigation_block(vcfg)))
    (out / "scenario.yaml").write_text(scn.source_text, encoding="utf-8")
    rows = write_truth_csv(str(out / "truth.csv"), truth, scn.truth.decimation)
    for sname, table, fname in (("usbl", "usbl_fixes", "usbl-truth.csv"),
                                ("gnss", "gnss_fixes", "gnss-truth.csv")):
        fixes = outputs[sname].tables.get(table, []) if sname in outputs else []
        if fixes:
            cols = list(fixes[0])
            lines = [",".join(cols)] + [",".join(str(f[c]) for c in cols) for f in fixes]
            (out / fname).write_text("\n".join(lines) + "\n", encoding="utf-8")
    sim_info = {
        "scenario": scn.name,
        "seed": scn.seed,
        **({"perfect": True} if scn.perfect else {}),
        "start_utc": utc_iso(scn.t0_unix),
        "duration_s": scn.duration_s,
        "truth": {"file": "truth.csv", "rate_hz": scn.truth.rate_hz,
                  "decimation": scn.truth.decimation, "rows": rows,
                  "geoid_sep_m": scn.geoid_sep_m,
                  "integrator": "Lobatto IIIA (Simpson) + Picard, 100 Hz; < 1 mm"},
        "sensors": infos,
        "ports": port_stats,
        "missing_encoders": missing,
    }
    (out / "sim-info.yaml").write_text(yaml.safe_dump(_plain(sim_info), sort_keys=False),
                                       encoding="utf-8")
    return RunResult(out, truth, outputs, port_stats, missing)


def _plain(x: Any) -> Any:
    """numpy scalars and tuples -> plain YAML-safe Python values."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x
