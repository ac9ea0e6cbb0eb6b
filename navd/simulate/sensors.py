"""Sensor models: what each instrument on the vehicle and the ship measures of the truth.

Each model takes the :class:`~navd.simulate.truth.Truth`, its configuration dataclass and a
``numpy.random.Generator`` and returns a :class:`SensorOutput`: the frames it sends (time
the first byte goes on the wire, relative to the truth's start, and the message dataclasses
one wire frame carries), the decoder options for the manifest and the sensor's *true*
parameters (biases, scale factor, which USBL fixes are outliers) for ``sim-info.yaml``.
Noise is drawn vectorised; only the message construction loops.

Measurement times are samples of the 100 Hz truth grid. Every sensor has a ``latency_s``
(measurement -> first byte on the wire) and, where its protocol carries a time stamp, a
``clock_offset_s`` (its clock minus UTC). The serial line is modelled by :func:`uart_chunks`.

Conventions (navd's, docs/conventions.md): body x forward, y starboard, z down; Euler
Z-Y-X body -> NED; lever arms in body metres from the vehicle reference point (the point
the truth describes); a sensor's ``mount_rpy_deg`` is the Z-Y-X rotation body -> sensor
case (see each config).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from drivers.messages import (
    Depth,
    DvlEnsemble,
    DvlVelocity,
    GnssErrorStats,
    GnssFix,
    GnssVelocity,
    Heading,
    ImuSample,
    Message,
    TimeOfDay,
    UsblFix,
)
from navd.simulate.truth import (
    WGS84_E2,
    Truth,
    euler_to_dcm,
    geodetic_to_ecef,
    offset_geodetic,
)

FloatArray = npt.NDArray[np.float64]

# --------------------------------------------------------------------------- configs


@dataclass
class SerialConfig:
    """The serial line: 8N1 at ``baud`` (10 bits a byte); the reader gets what arrived every
    ``read_interval_s`` (an FTDI latency-timer tick, or the event loop's wake-up), at most
    ``max_read_bytes`` per read (one USB packet)."""

    baud: int = 115200
    read_interval_s: float = 0.004
    max_read_bytes: int = 64


@dataclass
class AhrsConfig:
    """The attitude sensor: an Xsens MTi AHRS (``driver: xsens_mtdata2``, MTData2) or an
    iXblue INS (``driver: phins``, a Standard-protocol cycle: HEHDT, ATITUD, TIME__ on UTC,
    STDHRP, ALGSTS navigating, STATUS with UTC detected, HT_STS). Errors on the reported
    attitude: white noise, constant biases, a linear heading drift and a heading random
    walk; gyro white noise + bias (Xsens only: the Standard protocol has no rates). The
    INS's STDHRP sigmas are the errors it adds: hypot(white noise, bias) per angle."""

    enabled: bool = True
    port: str = "ahrs"
    driver: str = "xsens_mtdata2"
    rate_hz: float = 100.0
    latency_s: float = 0.002
    clock_offset_s: float = 0.0
    utc_time: bool = False
    frame: str = "ENU"
    roll_pitch_noise_deg: float = 0.01
    heading_noise_deg: float = 0.03
    roll_bias_deg: float = 0.0
    pitch_bias_deg: float = 0.0
    heading_bias_deg: float = 0.2
    heading_drift_deg_per_h: float = 0.0
    heading_random_walk_deg_per_sqrt_h: float = 0.0
    gyro_noise_radps: float = 2e-4
    gyro_bias_radps: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    accel_noise_mps2: float = 0.005
    mount_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    #: merged into the manifest's options; the Xsens gets ``clock: sample_time_fine``
    #: unless it says otherwise
    decoder_options: dict[str, Any] = field(default_factory=dict)
    serial: SerialConfig = field(default_factory=SerialConfig)


AHRS_DRIVERS = ("xsens_mtdata2", "phins", "mavlink")


@dataclass
class DvlConfig:
    """DVL bottom track: ``driver`` ``rdi_pd0`` (Teledyne RDI PD0, the default),
    ``nortek`` (Nortek DVL1000 DF21 bottom-track datagrams; FOM = ``noise_mps``, the noise
    it adds) or ``waterlinked`` (Water Linked A50 ``wrz`` reports; FOM and covariance from
    ``noise_mps``).

    ``mount_rpy_deg``: rotation (Z-Y-X, body -> DVL) of the DVL relative to its standard
    mounting: PD0 down-looking, beam 3 forward (instrument X = starboard, Y = forward,
    Z = up); Nortek down-looking, X arrow forward (instrument X = forward, Y = starboard,
    Z = down: the body axes); Water Linked: the residual misalignment after the DVL's own
    mounting rotation offset (its vehicle frame is x forward, y right, z down); e.g.
    ``[0, 0, 45]`` for the common 45 deg yaw. ``scale_factor`` is the actual ratio
    measured / true velocity (1.002 = reads 0.2 % high). Bottom lock exists when the
    altitude is within ``[min_altitude_m, max_altitude_m]`` and outside every
    ``lock_loss`` interval ``[t0, t1]`` (s from the start). ``frame``: the PD0 coordinate
    frame (instrument, ship or earth; earth uses the DVL's own compass:
    ``internal_heading_bias_deg``); None = the driver's own (:data:`DVL_FRAMES`: PD0
    instrument, Nortek instrument, Water Linked ship).

    ``water_track``: also report the water-mass velocity (the PD0 bottom-track section's
    reference layer): the vehicle's velocity through the water, i.e. over the ground minus
    ``current_mps`` (north, east: the water's velocity over the ground; the truth track
    is over the ground, so the current shows only here), with the same scale factor,
    ``water_noise_mps`` per axis, valid wherever the layer clears the bottom (altitude
    above ``water_min_altitude_m``, or no bottom in range), lock-loss intervals included.

    The DVL's own attitude (PD0 variable leader): its compass reads the vehicle's heading
    + ``internal_heading_bias_deg`` (misalignment, deviation) + white noise
    ``internal_attitude_noise_deg``; with ``magnetic`` it reads MAGNETIC north, i.e. the
    true heading minus the declination (the World Magnetic Model at the vehicle and the
    scenario's date, :mod:`navd.simulate.magnetic`, plus ``declination_anomaly_deg``, the
    local field's departure from the model: physics, kept by ``--perfect``). ``eb_deg``
    is the EB command (the fixed leader's heading bias), which the DVL adds to its compass
    before recording it and transforming with it (set to the declination, it records true
    headings); ``ea_deg`` the EA command (heading alignment), added for the earth-frame
    transformation only. The earth frame is rotated with that heading.

    ``misalignment_rpy_deg``: the residual misalignment the configuration is not told
    (Z-Y-X, body -> the DVL's true axes, after ``mount_rpy_deg``): a 0.5 deg pitch puts
    0.9 % of the forward speed into the vertical, whatever the scale factor.

    ``active_from_s`` / ``active_until_s``: the DVL records only inside that window (a
    glider's DVL starting a minute into the dive, stopped before surfacing).
    ``depth_source``: the variable leader's transducer depth (ED, dm) and pressure:
    ``truth`` (the true depth in ED, no pressure: the older scenarios'), ``pressure`` (its
    own pressure sensor: the UNESCO pressure of the true depth + ``pressure_bias_m`` +
    ``pressure_noise_m``, ED that depth) or ``fixed`` (no pressure sensor: ED is the
    ``fixed_depth_m`` setting, pressure 0). ``rtc_timezone_h``: the RTC is set
    to local time, UTC + this many hours (a setting, kept by ``--perfect``; the RTC is UTC
    + ``rtc_timezone_h`` h + ``clock_offset_s``)."""

    enabled: bool = True
    port: str = "dvl"
    driver: str = "rdi_pd0"
    rate_hz: float = 5.0
    latency_s: float = 0.03
    clock_offset_s: float = 0.0
    frame: str | None = None
    lever_arm_m: list[float] = field(default_factory=lambda: [0.6, 0.0, 0.4])
    mount_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    misalignment_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    scale_factor: float = 1.0
    noise_mps: float = 0.003
    error_vel_noise_mps: float = 0.003
    min_altitude_m: float = 0.5
    max_altitude_m: float = 90.0
    lock_loss: list[list[float]] = field(default_factory=list)
    range_noise_m: float = 0.02
    internal_heading_bias_deg: float = 0.0
    internal_attitude_noise_deg: float = 0.1
    beam_angle_deg: float = 30.0
    temperature_c: float = 4.0
    sound_speed_mps: float = 1500.0
    salinity_ppt: float = 35.0
    water_track: bool = False
    current_mps: list[float] = field(default_factory=lambda: [0.0, 0.0])
    water_noise_mps: float = 0.01
    water_min_altitude_m: float = 25.0
    magnetic: bool = False
    declination_anomaly_deg: float = 0.0
    ea_deg: float = 0.0
    eb_deg: float = 0.0
    active_from_s: float = 0.0
    active_until_s: float | None = None
    depth_source: str = "truth"
    pressure_noise_m: float = 0.02
    pressure_bias_m: float = 0.0
    fixed_depth_m: float = 0.0
    rtc_timezone_h: float = 0.0
    decoder_options: dict[str, Any] = field(default_factory=dict)
    serial: SerialConfig = field(default_factory=SerialConfig)


#: the DVL's ``depth_source`` values (:class:`DvlConfig`)
DVL_DEPTH_SOURCES = ("truth", "pressure", "fixed")


@dataclass
class DepthConfig:
    """Pressure/depth sensor: depth of the sensor (at its lever arm) + bias + noise; the
    pressure on the wire is the UNESCO 1983 pressure of that depth at the vehicle's TRUE
    latitude, plus ``atmospheric_dbar`` (0 = a gauge sensor). ``driver``:
    ``paroscientific`` (``*0001<pressure>`` in ``unit``) or ``valeport`` (``format``:
    ``pvips2`` or ``valeport_csv``, the CSV in ``unit``: dbar or m). The decoder is told
    ``latitude_deg`` = the scenario origin's latitude (what an operator would configure)."""

    enabled: bool = True
    port: str = "depth"
    driver: str = "paroscientific"
    rate_hz: float = 10.0
    latency_s: float = 0.02
    noise_m: float = 0.01
    bias_m: float = 0.0
    lever_arm_m: list[float] = field(default_factory=lambda: [0.0, 0.0, -0.3])
    unit: str = "psi"
    format: str = "pvips2"
    atmospheric_dbar: float = 0.0
    decoder_options: dict[str, Any] = field(default_factory=dict)
    serial: SerialConfig = field(default_factory=lambda: SerialConfig(baud=9600))


@dataclass
class GpsConfig:
    """Ship DGPS + heading: GGA/RMC/ZDA/HDT at ``rate_hz`` on whole UTC seconds.
    ``antenna_lever_arm_m``: antenna in ship axes (x fwd, y stbd, z down) from the ship's
    reference point (the point the truth's ship track describes); z < 0 = above water."""

    enabled: bool = True
    port: str = "gps"
    driver: str = "nmea"
    rate_hz: float = 1.0
    latency_s: float = 0.08
    sentences: list[str] = field(default_factory=lambda: ["HDT", "GGA", "RMC", "ZDA"])
    talker: str = "GP"
    heading_talker: str = "HE"
    noise_m: float = 0.3
    alt_noise_m: float = 0.5
    speed_noise_mps: float = 0.02
    heading_noise_deg: float = 0.05
    heading_bias_deg: float = 0.0
    antenna_lever_arm_m: list[float] = field(default_factory=lambda: [0.0, 0.0, -15.0])
    quality: int = 2
    num_sats: int = 12
    hdop: float = 0.8
    dgps_age_s: float = 2.0
    dgps_station: str = "0120"
    decoder_options: dict[str, Any] = field(default_factory=dict)
    serial: SerialConfig = field(default_factory=lambda: SerialConfig(baud=9600))


@dataclass
class GnssConfig:
    """The VEHICLE's own GNSS receiver (its antenna on the vehicle: a glider's, an AUV's at
    the surface, a survey boat's), as opposed to the ship's (:class:`GpsConfig`).

    An epoch every ``1 / rate_hz`` s on whole UTC multiples of it (1 Hz, 0.1 Hz = a GGA
    every 10 s, 5 Hz), ONLY while the antenna (``antenna_lever_arm_m``, body axes from the
    reference point; z < 0 = above it) is at least ``min_height_m`` above the sea surface,
    and from ``reacquire_s`` after it last came out of the water (the receiver's time to
    a fix after a dive; 0 at the start). Each epoch sends ``sentences`` in that order
    (GGA, RMC, VTG, GST, ZDA), all queued at once ``latency_s`` after the epoch. Position:
    the antenna + ``noise_m`` per horizontal axis (white), ``alt_noise_m`` vertically; GGA
    carries ``quality`` / ``num_sats`` / ``hdop`` (and the geoid separation); GST the
    receiver's own sigmas, ``noise_m`` x ``gst_scale`` (1 = honest); RMC/VTG the speed
    over ground + ``speed_noise_mps``.

    ``embed``: ``none`` (its own NMEA port, decoder option ``antenna: vehicle``) or ``pd0``
    (no port: the GGA / VTG go into the DVL's PD0 ensembles as WinRiver II 0x2022 blocks,
    each in the first ensemble after it, as WinRiver records a boat's GNSS; only GGA and
    VTG can)."""

    enabled: bool = True
    port: str = "gnss"
    driver: str = "nmea"
    rate_hz: float = 1.0
    latency_s: float = 0.05
    sentences: list[str] = field(default_factory=lambda: ["GGA", "RMC", "GST"])
    talker: str = "GP"
    noise_m: float = 1.0
    alt_noise_m: float = 2.0
    speed_noise_mps: float = 0.05
    gst_scale: float = 1.0
    antenna_lever_arm_m: list[float] = field(default_factory=lambda: [0.0, 0.0, -0.5])
    min_height_m: float = 0.0
    reacquire_s: float = 0.0
    quality: int = 1
    num_sats: int = 10
    hdop: float = 0.9
    embed: str = "none"
    decoder_options: dict[str, Any] = field(default_factory=dict)
    serial: SerialConfig = field(default_factory=lambda: SerialConfig(baud=9600))


GNSS_SENTENCES = ("GGA", "RMC", "VTG", "GST", "ZDA")
GNSS_EMBEDS = ("none", "pd0")


@dataclass
class NoiseStretch:
    """A stretch of the dive where the USBL's noise is ``factor`` times its model (ship
    noise, multipath, a thermocline): fixes valid in ``[from_s, until_s]`` (s from the start)."""

    from_s: float
    until_s: float
    factor: float


@dataclass
class UsblConfig:
    """The USBL: iXblue Posidonia (``driver: posidonia``, $PTSAG) or a Kongsberg HiPAP
    (``driver: kongsberg``: $PSIMSNS with the ship's heading, then $PSIMSSB in
    ``coordinates``: ``U,N``/``U,E`` UTM in ``utm_zone`` (default: the origin's zone),
    ``C,N``/``C,E`` north/east and ``C,H``/``P,H`` ship axes from the ship's reference
    point; its time is the reception, i.e. the reply + the one-way travel time ``T``,
    and its expected accuracy is the noise it adds: sqrt(2) x the per-axis sigma). A
    reply every ``interval_s`` from ``start_s`` while
    ``active_from_s <= t <= active_until_s`` (None = to the end). The fix's UTC time is the
    time the transponder replied (time of validity); the telegram's first byte leaves the
    USBL ``slant_range / sound_speed + processing_s + latency_s`` later. Horizontal noise
    per axis ``hypot(noise_floor_m, noise_fraction * slant_range)``; a fraction
    ``outlier_fraction`` of the fixes is displaced by ``outlier_min_m..outlier_max_m`` in a
    random direction; a fraction ``dropout_fraction`` (and every reply inside a
    ``dropouts`` interval) is lost. ``noise_schedule``: stretches where the noise (horizontal
    and depth) is multiplied by a factor (:class:`NoiseStretch`; the fix's true sigma in
    usbl-truth.csv includes it). ``ship_lines`` adds the ship's own $PTSAG (beacon 0)."""

    enabled: bool = True
    port: str = "usbl"
    driver: str = "posidonia"
    interval_s: float = 4.0
    start_s: float = 2.0
    active_from_s: float = 0.0
    active_until_s: float | None = None
    sound_speed_mps: float = 1500.0
    processing_s: float = 0.5
    latency_s: float = 0.01
    clock_offset_s: float = 0.0
    noise_fraction: float = 0.005
    noise_floor_m: float = 0.2
    depth_noise_fraction: float = 0.002
    depth_noise_floor_m: float = 0.3
    outlier_fraction: float = 0.0
    outlier_min_m: float = 20.0
    outlier_max_m: float = 60.0
    dropout_fraction: float = 0.0
    dropouts: list[list[float]] = field(default_factory=list)
    noise_schedule: list[NoiseStretch] = field(default_factory=list)
    beacon_id: int = 1
    transponder_lever_arm_m: list[float] = field(default_factory=lambda: [0.0, 0.0, -0.8])
    ship_transducer_lever_arm_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 6.0])
    ship_lines: bool = False
    coordinates: str = "U,N"
    #: the APOS's UTM zone and hemisphere (default: the scenario origin's)
    utm_zone: int | None = None
    utm_hemisphere: str | None = None
    decoder_options: dict[str, Any] = field(default_factory=dict)
    serial: SerialConfig = field(default_factory=lambda: SerialConfig(baud=38400))


#: ``nmea``: a topside USBL sending its fix of the vehicle as a GGA (``gga: usbl``)
USBL_DRIVERS = ("posidonia", "kongsberg", "nmea")


# --------------------------------------------------------------------------- outputs


@dataclass
class SensorOutput:
    """One port's simulated output.

    ``t_tx``: per frame, the time (s from the truth's start) its first byte goes on the
    wire; ``frames()``: an iterator over the same frames' message tuples (one wire frame
    each; the NMEA RMC frame carries ``(GnssFix, GnssVelocity)``). ``info`` holds the true
    sensor parameters for ``sim-info.yaml``; ``tables`` per-event truth rows (USBL fixes).
    """

    port: str
    driver: str
    t_tx: FloatArray
    make_frames: Any
    latency_s: float
    options: dict[str, Any]
    serial: SerialConfig
    info: dict[str, Any]
    tables: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    def frames(self) -> Iterator[tuple[Message, ...]]:
        it: Iterator[tuple[Message, ...]] = self.make_frames()
        return it


def _rows(*cols: Any, block: int = 8192) -> Iterator[tuple[Any, ...]]:
    """Row tuples of the column arrays, converted to Python values a block at a time (so a
    6-hour AHRS stream never exists as millions of Python objects at once)."""
    n = len(cols[0])
    for a in range(0, n, block):
        yield from zip(*(np.asarray(c)[a:a + block].tolist() for c in cols), strict=True)


def _indices(truth: Truth, rate_hz: float, phase_s: float = 0.0) -> npt.NDArray[np.int64]:
    step = (1.0 / truth.dt) / rate_hz
    k = round(step)
    if k < 1 or abs(step - k) > 1e-9:
        raise ValueError(f"rate {rate_hz} Hz does not divide the truth rate {1 / truth.dt} Hz")
    first = round(phase_s / truth.dt) % k
    return np.arange(first, len(truth), k, dtype=np.int64)


def _rot_z(a: FloatArray) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    r = np.zeros((*np.shape(a), 3, 3))
    r[..., 0, 0] = c
    r[..., 0, 1] = -s
    r[..., 1, 0] = s
    r[..., 1, 1] = c
    r[..., 2, 2] = 1.0
    return r


def _mount(rpy_deg: list[float]) -> FloatArray:
    r, p, y = (math.radians(v) for v in rpy_deg)
    out: FloatArray = euler_to_dcm(np.array(r), np.array(p), np.array(y))
    return out


def _active(truth: Truth, idx: npt.NDArray[np.int64], t_from: float,
            t_until: float | None) -> npt.NDArray[np.int64]:
    """The sample indices inside a sensor's recording window ``[t_from, t_until]`` (s from
    the start; None = to the end)."""
    if not t_from and t_until is None:
        return idx
    t = truth.t[idx]
    keep = t >= t_from - 1e-9
    if t_until is not None:
        keep &= t <= t_until + 1e-9
    out: npt.NDArray[np.int64] = idx[keep]
    return out


def _in_intervals(t: FloatArray, intervals: list[list[float]]) -> npt.NDArray[np.bool_]:
    m = np.zeros(len(t), dtype=bool)
    for a, b in intervals:
        m |= (t >= a) & (t <= b)
    return m


def _wrap360(a: FloatArray) -> FloatArray:
    out: FloatArray = np.mod(a, 360.0)
    return out


def normal_gravity(lat: FloatArray) -> FloatArray:
    """Somigliana normal gravity on the WGS-84 ellipsoid (m/s^2)."""
    s2 = np.sin(lat) ** 2
    out: FloatArray = 9.7803253359 * (1.0 + 0.00193185265241 * s2) / np.sqrt(1.0 - WGS84_E2 * s2)
    return out


# --------------------------------------------------------------------------- AHRS


def simulate_ahrs(truth: Truth, cfg: AhrsConfig, rng: np.random.Generator) -> SensorOutput:
    """Xsens MTi at ``rate_hz``: Euler angles, rate of turn and specific force of its case."""
    idx = _indices(truth, cfg.rate_hz)
    n = len(idx)
    t = truth.t[idx]
    r_nb = truth.rot_nb(idx)
    r_bs = _mount(cfg.mount_rpy_deg)
    r_ns = r_nb @ r_bs
    roll = np.arctan2(r_ns[:, 2, 1], r_ns[:, 2, 2])
    pitch = -np.arcsin(np.clip(r_ns[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r_ns[:, 1, 0], r_ns[:, 0, 0])
    dt = t[1] - t[0] if n > 1 else 1.0 / cfg.rate_hz
    walk = np.cumsum(rng.normal(0.0, cfg.heading_random_walk_deg_per_sqrt_h
                                * math.sqrt(dt / 3600.0), n))
    roll_e = cfg.roll_bias_deg + rng.normal(0.0, cfg.roll_pitch_noise_deg, n)
    pitch_e = cfg.pitch_bias_deg + rng.normal(0.0, cfg.roll_pitch_noise_deg, n)
    heading_e = (cfg.heading_bias_deg + cfg.heading_drift_deg_per_h * t / 3600.0 + walk
                 + rng.normal(0.0, cfg.heading_noise_deg, n))
    roll_m = np.degrees(roll) + roll_e
    roll_m = (roll_m + 180.0) % 360.0 - 180.0
    pitch_m = np.degrees(pitch) + pitch_e
    heading_m = _wrap360(np.degrees(yaw) + heading_e)
    rate_s = truth.rate_b[idx] @ r_bs  # R_bs^T w_b, row-wise
    rate_s = rate_s + np.asarray(cfg.gyro_bias_radps) + rng.normal(0.0, cfg.gyro_noise_radps,
                                                                    (n, 3))
    g_n = np.zeros((n, 3))
    g_n[:, 2] = normal_gravity(truth.lat[idx])
    f_b = np.einsum("kji,kj->ki", r_nb, truth.accel_n[idx] - g_n)
    f_s = f_b @ r_bs + rng.normal(0.0, cfg.accel_noise_mps2, (n, 3))
    stf0 = int(rng.integers(0, 2**31))
    pc0 = int(rng.integers(0, 2**16))
    t_unix = truth.t0_unix + t
    t_tx = t + cfg.latency_s
    info = {
        "heading_bias_deg": cfg.heading_bias_deg,
        "heading_drift_deg_per_h": cfg.heading_drift_deg_per_h,
        "heading_random_walk_deg_per_sqrt_h": cfg.heading_random_walk_deg_per_sqrt_h,
        "heading_walk_final_deg": float(walk[-1]) if n else 0.0,
        "roll_bias_deg": cfg.roll_bias_deg,
        "pitch_bias_deg": cfg.pitch_bias_deg,
        "gyro_bias_radps": list(cfg.gyro_bias_radps),
        "mount_rpy_deg": list(cfg.mount_rpy_deg),
        "latency_s": cfg.latency_s,
        "clock_offset_s": cfg.clock_offset_s,
        "sample_time_fine_at_start": stf0,
        "samples": n,
    }
    cols = (t_unix, roll_m, pitch_m, heading_m, rate_s, f_s)
    if cfg.driver == "phins":
        return _phins_output(cfg, t_unix, roll_m, pitch_m, heading_m, t_tx, info)

    def frames() -> Iterator[tuple[Message, ...]]:
        lat_s = cfg.latency_s
        off = cfg.clock_offset_s
        utc = cfg.utc_time
        for k, (tu, r, p, h, w, f) in enumerate(_rows(*cols)):
            yield (ImuSample(
                t_rx=tu + lat_s, t_valid=tu,
                packet_counter=(pc0 + k) & 0xFFFF,
                sample_time_fine=(stf0 + round((tu - truth.t0_unix + off) * 1e4)) & 0xFFFFFFFF,
                utc_unix=(tu + off) if utc else None,
                roll_deg=r, pitch_deg=p, heading_deg=h,
                rate_body_radps=(w[0], w[1], w[2]),
                accel_body_mps2=(f[0], f[1], f[2]),
                reported_frame=cfg.frame,
            ),)

    opts: dict[str, Any] = {"latency_s": cfg.latency_s, "clock": "sample_time_fine"}
    if cfg.driver == "mavlink":  # an autopilot's ATTITUDE: stamped on arrival
        opts = {"latency_s": cfg.latency_s}
    opts.update(cfg.decoder_options)
    return SensorOutput(cfg.port, cfg.driver, t_tx, frames, cfg.latency_s, opts, cfg.serial,
                        info, {"arrays": []})


#: the status words of an aligned INS on UTC: ALGSTS navigation; STATUS MSB "UTC
#: detected"; HT_STS system OK, serial in/out, electronics, FOG, accelerometers, CPU,
#: temperature OK (drivers/phins.py)
PHINS_STATUS: dict[str, tuple[int, ...]] = {
    "ALGSTS": (0x00000001, 0x00000000),
    "STATUS": (0x00000000, 0x00000200),
    "HT_STS": (0x00015551,),
}


def _phins_output(cfg: AhrsConfig, t_unix: FloatArray, roll: FloatArray, pitch: FloatArray,
                  heading: FloatArray, t_tx: FloatArray, info: dict[str, Any]) -> SensorOutput:
    """The iXblue Standard-protocol cycle: attitude on UTC (+ clock offset), the STDHRP
    sigmas of the errors added, aligned status words."""
    sig_h = math.hypot(cfg.heading_noise_deg, cfg.heading_bias_deg)
    sig_r = math.hypot(cfg.roll_pitch_noise_deg, cfg.roll_bias_deg)
    sig_p = math.hypot(cfg.roll_pitch_noise_deg, cfg.pitch_bias_deg)
    info["stdhrp_deg"] = [sig_h, sig_r, sig_p]
    cols = (t_unix, roll, pitch, heading)

    def frames() -> Iterator[tuple[Message, ...]]:
        lat_s, off = cfg.latency_s, cfg.clock_offset_s
        for tu, r, p, h in _rows(*cols):
            yield (ImuSample(
                t_rx=tu + lat_s, t_valid=tu + off, utc_unix=tu + off, roll_deg=r,
                pitch_deg=p, heading_deg=h, heading_sigma_deg=sig_h, roll_sigma_deg=sig_r,
                pitch_sigma_deg=sig_p, reported=dict(PHINS_STATUS),
            ),)

    opts: dict[str, Any] = {"latency_s": cfg.latency_s}
    opts.update(cfg.decoder_options)
    return SensorOutput(cfg.port, cfg.driver, t_tx, frames, cfg.latency_s, opts, cfg.serial,
                        info, {"arrays": []})


# --------------------------------------------------------------------------- DVL

#: body axes from the standard-mounted instrument axes (X stbd, Y fwd, Z up): v_b = P v_i
_P_BODY_FROM_INSTRUMENT = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: the frames each DVL driver can report, its default first
DVL_FRAMES: dict[str, tuple[str, ...]] = {
    "rdi_pd0": ("instrument", "ship", "earth"),
    "nortek": ("instrument",),  # DF21: XYZ only
    "waterlinked": ("ship",),  # its vehicle frame, after its own mounting rotation
}


def dvl_frame(cfg: DvlConfig) -> str:
    """The coordinate frame the DVL reports: ``cfg.frame`` or the driver's default."""
    if cfg.driver not in DVL_FRAMES:
        raise ValueError(f"dvl.driver must be one of {', '.join(DVL_FRAMES)}, got {cfg.driver!r}")
    frames = DVL_FRAMES[cfg.driver]
    frame = cfg.frame if cfg.frame is not None else frames[0]
    if frame not in frames:
        raise ValueError(f"dvl.frame must be {' or '.join(frames)} for {cfg.driver}, "
                         f"got {frame!r}")  # fmt: skip
    return frame


def dvl_body_from_instrument(mount_rpy_deg: list[float], driver: str = "rdi_pd0") -> FloatArray:
    """R such that ``v_body = R @ v_instrument`` for a DVL mounted at ``mount_rpy_deg``
    (a Nortek's or a Water Linked's standard axes are the body axes)."""
    if driver != "rdi_pd0":
        return _mount(mount_rpy_deg)
    out: FloatArray = _mount(mount_rpy_deg) @ _P_BODY_FROM_INSTRUMENT
    return out


def simulate_dvl(truth: Truth, cfg: DvlConfig, rng: np.random.Generator) -> SensorOutput:
    """Bottom-track velocity of the DVL at its lever arm, in its coordinate frame, as PD0
    ensembles, Nortek DF21 records or Water Linked wrz reports (``cfg.driver``)."""
    frame = dvl_frame(cfg)
    if cfg.water_track and cfg.driver != "rdi_pd0":
        raise ValueError(f"dvl.water_track: the {cfg.driver} simulation has no water track")
    if cfg.depth_source not in DVL_DEPTH_SOURCES:
        raise ValueError(f"dvl.depth_source must be one of {', '.join(DVL_DEPTH_SOURCES)}, "
                         f"got {cfg.depth_source!r}")
    idx = _active(truth, _indices(truth, cfg.rate_hz), cfg.active_from_s, cfg.active_until_s)
    n = len(idx)
    t = truth.t[idx]
    lever = np.asarray(cfg.lever_arm_m, dtype=float)
    r_nb = truth.rot_nb(idx)
    v_b = truth.vel_b[idx] + np.cross(truth.rate_b[idx], lever)
    r_bi = dvl_body_from_instrument(cfg.mount_rpy_deg, cfg.driver)
    head_err = np.radians(cfg.internal_heading_bias_deg
                          + rng.normal(0.0, cfg.internal_attitude_noise_deg, n))
    decl = np.zeros(n)
    if cfg.magnetic and n:
        from navd.simulate.magnetic import declination_track_deg

        decl = declination_track_deg(truth.lat[idx], truth.lon[idx], truth.t0_unix + t)
        decl = decl + cfg.declination_anomaly_deg
    # the recorded heading's error (compass + EB - declination) and the earth transform's
    rec_err = head_err + np.radians(cfg.eb_deg - decl)
    rot_err = rec_err + math.radians(cfg.ea_deg)

    def in_frame(v_body: FloatArray) -> FloatArray:
        if frame == "instrument":
            return v_body @ r_bi  # R_bi^T v per row
        if frame == "ship" and cfg.driver == "waterlinked":  # its vehicle frame, permuted
            v_w = v_body @ r_bi  # forward, right, down after the residual misalignment
            return np.stack((v_w[:, 1], v_w[:, 0], -v_w[:, 2]), axis=-1)
        if frame == "ship":
            return np.stack((v_body[:, 1], v_body[:, 0], -v_body[:, 2]), axis=-1)
        v_n = np.einsum("kij,kj->ki", r_nb, v_body)
        v_n = np.einsum("kij,kj->ki", _rot_z(rot_err), v_n)
        return np.stack((v_n[:, 1], v_n[:, 0], -v_n[:, 2]), axis=-1)

    mis = _mount(cfg.misalignment_rpy_deg)
    v_true = in_frame(v_b @ mis)  # R_mis^T v per row: the velocity in the DVL's true axes
    v_meas = cfg.scale_factor * v_true + rng.normal(0.0, cfg.noise_mps, (n, 3))
    err_vel = rng.normal(0.0, cfg.error_vel_noise_mps, n)
    d_lever = (r_nb @ lever)[:, 2]
    depth_dvl = truth.depth[idx] + d_lever
    altitude = truth.seabed_depth[idx] - depth_dvl
    lock = (altitude >= cfg.min_altitude_m) & (altitude <= cfg.max_altitude_m)
    lock &= ~_in_intervals(t, cfg.lock_loss)
    ranges = altitude[:, None] + rng.normal(0.0, cfg.range_noise_m, (n, 4))
    heading_int = _wrap360(np.degrees(truth.heading[idx] + rec_err))
    pitch_int = np.degrees(truth.pitch[idx]) + rng.normal(0, cfg.internal_attitude_noise_deg, n)
    roll_int = np.degrees(truth.roll[idx]) + rng.normal(0, cfg.internal_attitude_noise_deg, n)
    t_unix = truth.t0_unix + t
    t_tx = t + cfg.latency_s
    lost = np.flatnonzero(~lock)
    if cfg.water_track:  # drawn last, so that enabling it leaves the other noise as it was
        cur = np.array([cfg.current_mps[0], cfg.current_mps[1], 0.0])
        v_water_b = v_b - np.einsum("kji,j->ki", r_nb, cur)  # R_bn c per row
        w_meas = cfg.scale_factor * in_frame(v_water_b @ mis) + rng.normal(
            0.0, cfg.water_noise_mps, (n, 3))
        w_ok = (altitude >= cfg.water_min_altitude_m) | (altitude > cfg.max_altitude_m)
    else:
        w_meas = np.zeros((n, 3))
        w_ok = np.zeros(n, dtype=bool)
    # the variable leader's depth and pressure (drawn after everything else, too)
    ed = np.maximum(depth_dvl, 0.0)
    pressure: list[float | None] = [None] * n
    if cfg.depth_source == "pressure":
        from drivers.seawater import pressure_from_depth

        d_meas = depth_dvl + cfg.pressure_bias_m + rng.normal(0.0, cfg.pressure_noise_m, n)
        ed = np.maximum(d_meas, 0.0)
        pressure = pressure_from_depth(d_meas, np.degrees(truth.lat[idx])).tolist()
    elif cfg.depth_source == "fixed":
        ed = np.full(n, cfg.fixed_depth_m)
    info = {
        "scale_factor": cfg.scale_factor,
        "noise_mps": cfg.noise_mps,
        "frame": frame,
        "lever_arm_m": list(cfg.lever_arm_m),
        "mount_rpy_deg": list(cfg.mount_rpy_deg),
        "body_from_instrument": r_bi.round(12).tolist(),
        "internal_heading_bias_deg": cfg.internal_heading_bias_deg,
        "latency_s": cfg.latency_s,
        "clock_offset_s": cfg.clock_offset_s,
        "ensembles": n,
        "no_bottom_lock": len(lost),
        "lock_loss_intervals_s": _runs(t, ~lock),
        "water_track": cfg.water_track,
        "current_mps": list(cfg.current_mps),
        "water_noise_mps": cfg.water_noise_mps,
        "no_water_track": int((~w_ok).sum()) if cfg.water_track else n,
    }
    if any(cfg.misalignment_rpy_deg):
        info["misalignment_rpy_deg"] = list(cfg.misalignment_rpy_deg)
    if cfg.active_from_s or cfg.active_until_s is not None:
        info["recording_s"] = [round(float(t[0]), 3), round(float(t[-1]), 3)] if n else []
    if cfg.magnetic or cfg.eb_deg or cfg.ea_deg:
        from navd.simulate.magnetic import model_name

        info.update({
            "magnetic": cfg.magnetic, "eb_deg": cfg.eb_deg, "ea_deg": cfg.ea_deg,
            "declination_model": model_name(truth.t0_unix) if cfg.magnetic else None,
            "declination_anomaly_deg": cfg.declination_anomaly_deg,
            "declination_deg": [round(float(decl.min()), 4), round(float(decl.max()), 4)]
            if n else [],
            # recorded heading - true heading, the white noise aside: min, max
            "heading_error_deg": [round(float(x), 4) for x in (
                cfg.internal_heading_bias_deg + cfg.eb_deg - decl.max(),
                cfg.internal_heading_bias_deg + cfg.eb_deg - decl.min())] if n else [],
        })
    if cfg.depth_source != "truth":
        info.update({"depth_source": cfg.depth_source, "pressure_noise_m": cfg.pressure_noise_m,
                     "pressure_bias_m": cfg.pressure_bias_m, "fixed_depth_m": cfg.fixed_depth_m})
    if cfg.rtc_timezone_h:
        info["rtc_timezone_h"] = cfg.rtc_timezone_h
    if cfg.driver != "rdi_pd0":
        info["driver"] = cfg.driver
        make = _nortek_frames if cfg.driver == "nortek" else _waterlinked_frames
        # the sensor's own latency is in its datagrams (Nortek DT2, Water Linked tot - tov):
        # the manifest declares only the transport's
        return SensorOutput(cfg.port, cfg.driver, t_tx, make(cfg, truth, t_unix, v_meas,
                            err_vel, lock, ranges, depth_dvl), 0.0, {"latency_s": 0.0,
                            **cfg.decoder_options}, cfg.serial, info)  # fmt: skip
    cols = (t_unix, v_meas, err_vel, lock, ranges, heading_int, pitch_int, roll_int, ed,
            w_meas, w_ok, pressure)
    rtc_off = cfg.clock_offset_s + cfg.rtc_timezone_h * 3600.0
    # EZ's heading bit: a magnetic compass is the DVL's own sensor; without ``magnetic`` its
    # heading reads true north, as a heading fed from the vehicle's gyro would
    heading_own = bool(cfg.magnetic)

    def frames() -> Iterator[tuple[Message, ...]]:
        lat_s = cfg.latency_s
        for k, (tu, v, e, ok, rg, hd, pt, rl, dd, w, wok, pr) in enumerate(_rows(*cols)):
            ens_no = k + 1
            rtc = tu + rtc_off
            ens = DvlEnsemble(
                t_rx=tu + lat_s, t_valid=rtc, ensemble_number=ens_no,
                coordinate_frame=frame, heading_deg=hd, pitch_deg=pt, roll_deg=rl,
                temperature_c=cfg.temperature_c, transducer_depth_m=dd,
                sound_speed_mps=cfg.sound_speed_mps, salinity_ppt=cfg.salinity_ppt,
                pressure_dbar=pr, rtc_unix=rtc, beam_angle_deg=cfg.beam_angle_deg,
                convex=True, num_cells=0, heading_alignment_deg=cfg.ea_deg,
                heading_bias_deg=cfg.eb_deg, heading_from_sensor=heading_own,
            )
            if ok:
                vel: tuple[float, float, float] | None = (v[0], v[1], v[2])
                rep: tuple[float | None, float | None, float | None, float | None] = (
                    -v[0], -v[1], -v[2], e)
                rng4: tuple[float | None, ...] | None = (rg[0], rg[1], rg[2], rg[3])
                corr, pg = (200, 200, 200, 200), (100, 100, 100, 100)
                alt: float | None = sum(rg) / 4
            else:
                vel, rep, rng4, alt = None, (None, None, None, None), None, None
                corr, pg = (0, 0, 0, 0), (0, 0, 0, 0)
            bt = DvlVelocity(
                t_rx=tu + lat_s, t_valid=rtc, kind="bottom", coordinate_frame=frame,
                reported_mps=rep, vel_mps=vel, vel_frame=frame,
                error_vel_mps=e if ok else None, range_m=rng4,  # type: ignore[arg-type]
                altitude_m=alt, ensemble_number=ens_no, correlation=corr,
                eval_amplitude=(60, 60, 60, 60), percent_good=pg,
            )
            if not cfg.water_track:
                yield (ens, bt)
                continue
            wt = DvlVelocity(
                t_rx=tu + lat_s, t_valid=rtc, kind="water", coordinate_frame=frame,
                reported_mps=(-w[0], -w[1], -w[2], 0.0) if wok else (None,) * 4,
                vel_mps=(w[0], w[1], w[2]) if wok else None, vel_frame=frame,
                error_vel_mps=0.0 if wok else None, range_m=(None,) * 4,
                ensemble_number=ens_no, correlation=(150,) * 4 if wok else (0,) * 4,
                eval_amplitude=(40,) * 4 if wok else (0,) * 4,
                percent_good=(100,) * 4 if wok else (0,) * 4,
            )
            yield (ens, bt, wt)

    opts = {"latency_s": cfg.latency_s}
    opts.update(cfg.decoder_options)
    return SensorOutput(cfg.port, cfg.driver, t_tx, frames, cfg.latency_s, opts, cfg.serial,
                        info)


def _nortek_frames(
    cfg: DvlConfig, truth: Truth, t_unix: FloatArray, v_meas: FloatArray, err_vel: FloatArray,
    lock: npt.NDArray[np.bool_], ranges: FloatArray, depth_dvl: FloatArray,
) -> Any:
    """``(DvlEnsemble, DvlVelocity)`` per DF21 record: XYZ in the instrument frame, Z1/Z2
    the vertical velocity -/+ half the error-velocity noise, FOM = ``noise_mps`` (the
    1-sigma the simulation adds per axis), beam distances = the ranges; the record's time
    = UTC + ``clock_offset_s``, DT2 = -``latency_s`` (echo to the datagram's first byte)."""
    from drivers.seawater import pressure_from_depth

    lat0 = math.degrees(float(truth.lat[0]))

    def frames() -> Iterator[tuple[Message, ...]]:
        lat_s, off, sigma = cfg.latency_s, cfg.clock_offset_s, cfg.noise_mps
        for tu, v, e, ok, rg, dd in _rows(t_unix, v_meas, err_vel, lock, ranges, depth_dvl):
            ens = DvlEnsemble(
                t_rx=tu + lat_s, t_valid=tu + off, ensemble_number=None,
                coordinate_frame="instrument", heading_deg=None, pitch_deg=None,
                roll_deg=None, temperature_c=cfg.temperature_c, transducer_depth_m=None,
                sound_speed_mps=cfg.sound_speed_mps,
                pressure_dbar=pressure_from_depth(max(dd, 0.0), lat0), rtc_unix=tu + off,
                bit_result=0, num_beams=4,
            )  # fmt: skip
            if ok:
                vel = DvlVelocity(
                    t_rx=tu + lat_s, t_valid=tu, kind="bottom", coordinate_frame="instrument",
                    reported_mps=(v[0], v[1], v[2] - e / 2, v[2] + e / 2),
                    vel_mps=(v[0], v[1], v[2]), vel_frame="instrument",
                    range_m=(rg[0], rg[1], rg[2], rg[3]), sigma_mps=sigma,
                )  # fmt: skip
            else:
                vel = DvlVelocity(
                    t_rx=tu + lat_s, t_valid=tu, kind="bottom", coordinate_frame="instrument",
                    reported_mps=(None,) * 4, vel_mps=None, vel_frame="instrument",
                    range_m=(None,) * 4,
                )  # fmt: skip
            yield (ens, vel)

    return frames


def _waterlinked_frames(
    cfg: DvlConfig, truth: Truth, t_unix: FloatArray, v_meas: FloatArray, err_vel: FloatArray,
    lock: npt.NDArray[np.bool_], ranges: FloatArray, depth_dvl: FloatArray,
) -> Any:
    """``(DvlVelocity,)`` per wrz report, in the ship frame (the A50's vehicle frame
    permuted); FOM = ``noise_mps``; time of validity = UTC + ``clock_offset_s`` on the
    DVL's clock, of transmission ``latency_s`` later; the altitude = the mean range."""

    def frames() -> Iterator[tuple[Message, ...]]:
        lat_s, off, sigma = cfg.latency_s, cfg.clock_offset_s, cfg.noise_mps
        for tu, v, ok, rg in _rows(t_unix, v_meas, lock, ranges):
            t_dvl = tu + off
            if ok:
                yield (DvlVelocity(
                    t_rx=t_dvl + lat_s, t_valid=t_dvl, kind="bottom", coordinate_frame="vehicle",
                    reported_mps=(v[1], v[0], -v[2], None), vel_mps=(v[0], v[1], v[2]),
                    vel_frame="ship", altitude_m=sum(rg) / 4, sigma_mps=sigma,
                ),)  # fmt: skip
            else:
                yield (DvlVelocity(
                    t_rx=t_dvl + lat_s, t_valid=t_dvl, kind="bottom", coordinate_frame="vehicle",
                    reported_mps=(0.0, 0.0, 0.0, None), vel_mps=None, vel_frame="ship",
                ),)  # fmt: skip

    return frames


def _runs(t: FloatArray, mask: npt.NDArray[np.bool_]) -> list[list[float]]:
    """Intervals ``[t_first, t_last]`` of consecutive True samples."""
    if not mask.any():
        return []
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return [[round(float(t[a]), 3), round(float(t[b]), 3)] for a, b in zip(starts, ends,
                                                                          strict=True)]


# --------------------------------------------------------------------------- depth


def simulate_depth(truth: Truth, cfg: DepthConfig, rng: np.random.Generator) -> SensorOutput:
    """Depth of the pressure sensor at its lever arm (m) + bias + noise, with its pressure
    (dbar, UNESCO 1983 at the vehicle's latitude: ``drivers.seawater``)."""
    from drivers.seawater import pressure_from_depth

    idx = _indices(truth, cfg.rate_hz)
    n = len(idx)
    t = truth.t[idx]
    lever = np.asarray(cfg.lever_arm_m, dtype=float)
    d_true = truth.depth[idx] + (truth.rot_nb(idx) @ lever)[:, 2]
    d_meas = d_true + cfg.bias_m + rng.normal(0.0, cfg.noise_m, n)
    lat_deg = np.degrees(truth.lat[idx])
    p_dbar = pressure_from_depth(d_meas, lat_deg) + cfg.atmospheric_dbar
    t_unix = truth.t0_unix + t
    info = {"bias_m": cfg.bias_m, "noise_m": cfg.noise_m, "lever_arm_m": list(cfg.lever_arm_m),
            "latency_s": cfg.latency_s, "samples": n, "atmospheric_dbar": cfg.atmospheric_dbar,
            "pressure_model": "UNESCO 1983 (drivers.seawater), latitude of the vehicle"}
    cols = (t_unix, d_meas, p_dbar)

    def frames() -> Iterator[tuple[Message, ...]]:
        for tu, d, p in _rows(*cols):
            yield (Depth(t_rx=tu + cfg.latency_s, t_valid=tu, depth_m=d, pressure_dbar=p),)

    opts: dict[str, Any] = {"latency_s": cfg.latency_s,
                            "latitude_deg": round(math.degrees(float(truth.lat[0])), 4),
                            "atmospheric_dbar": cfg.atmospheric_dbar}
    if cfg.driver == "paroscientific" or cfg.format == "valeport_csv":
        opts["unit"] = cfg.unit
    opts.update(cfg.decoder_options)
    return SensorOutput(cfg.port, cfg.driver, t + cfg.latency_s, frames, cfg.latency_s, opts,
                        cfg.serial, info)


# --------------------------------------------------------------------------- ship GPS


def _ship_rot(heading: FloatArray) -> FloatArray:
    return _rot_z(heading)


def simulate_gps(truth: Truth, cfg: GpsConfig, rng: np.random.Generator) -> SensorOutput:
    """The ship's DGPS antenna position and the ship's heading, on whole UTC seconds."""
    step_s = 1.0 / cfg.rate_hz
    # whole UTC seconds (multiples of the period) inside the run
    first = math.ceil(truth.t0_unix / step_s) * step_s - truth.t0_unix
    idx = truth.index(np.arange(first, truth.t[-1] + 1e-9, step_s))
    idx = np.unique(idx)
    n = len(idx)
    t = truth.t[idx]
    lever = np.asarray(cfg.antenna_lever_arm_m, dtype=float)
    d_n = _ship_rot(truth.ship_heading[idx]) @ lever
    noise = np.stack((rng.normal(0, cfg.noise_m, n), rng.normal(0, cfg.noise_m, n),
                      rng.normal(0, cfg.alt_noise_m, n)), axis=-1)
    lat, lon, h = offset_geodetic(truth.ship_lat[idx], truth.ship_lon[idx],
                                  np.full(n, truth.geoid_sep_m), d_n + noise)
    alt_msl = h - truth.geoid_sep_m
    vel = truth.ship_vel_n[idx, :2] + rng.normal(0, cfg.speed_noise_mps, (n, 2))
    sog = np.hypot(vel[:, 0], vel[:, 1])
    cog = _wrap360(np.degrees(np.arctan2(vel[:, 1], vel[:, 0])))
    hdg = _wrap360(np.degrees(truth.ship_heading[idx]) + cfg.heading_bias_deg
                   + rng.normal(0, cfg.heading_noise_deg, n))
    t_unix = truth.t0_unix + t
    wanted = [s.upper() for s in cfg.sentences]
    bad = sorted(set(wanted) - {"GGA", "RMC", "ZDA", "HDT"})
    if bad:
        raise ValueError(f"gps.sentences: unsupported {bad}; use GGA, RMC, ZDA, HDT")
    per_fix = len(wanted)
    # every sentence of a fix is queued at the same instant; the UART serialises them
    t_tx = np.repeat(t + cfg.latency_s, per_fix)
    info = {"noise_m": cfg.noise_m, "alt_noise_m": cfg.alt_noise_m,
            "heading_bias_deg": cfg.heading_bias_deg, "heading_noise_deg": cfg.heading_noise_deg,
            "antenna_lever_arm_m": list(cfg.antenna_lever_arm_m), "latency_s": cfg.latency_s,
            "geoid_sep_m": truth.geoid_sep_m, "fixes": n}
    cols = (t_unix, np.degrees(lat), np.degrees(lon), alt_msl, sog, cog, hdg)

    def frames() -> Iterator[tuple[Message, ...]]:
        lat_s = cfg.latency_s
        for tu, la, lo, alt, s, c, hd in _rows(*cols):
            tr = tu + lat_s
            for sentence in wanted:
                if sentence == "GGA":
                    yield (GnssFix(t_rx=tr, t_valid=tu, lat_deg=la, lon_deg=lo,
                                   quality=cfg.quality, num_sats=cfg.num_sats, hdop=cfg.hdop,
                                   alt_msl_m=alt, geoid_sep_m=truth.geoid_sep_m,
                                   dgps_age_s=cfg.dgps_age_s, dgps_station=cfg.dgps_station,
                                   talker=cfg.talker, sentence="GGA"),)
                elif sentence == "RMC":
                    yield (GnssFix(t_rx=tr, t_valid=tu, lat_deg=la, lon_deg=lo,
                                   quality=cfg.quality, talker=cfg.talker, sentence="RMC"),
                           GnssVelocity(t_rx=tr, t_valid=tu, sog_mps=s, cog_deg=c,
                                        talker=cfg.talker, sentence="RMC"))
                elif sentence == "ZDA":
                    yield (TimeOfDay(t_rx=tr, t_valid=tu, utc_unix=tu, talker=cfg.talker),)
                else:
                    yield (Heading(t_rx=tr, t_valid=tr - lat_s, heading_deg=hd,
                                   talker=cfg.heading_talker, sentence="HDT"),)

    opts = {"latency_s": cfg.latency_s}
    opts.update(cfg.decoder_options)
    return SensorOutput(cfg.port, cfg.driver, t_tx, frames, cfg.latency_s, opts, cfg.serial,
                        info)


# --------------------------------------------------------------------------- vehicle GNSS


def gnss_epochs(truth: Truth, cfg: GnssConfig) -> tuple[npt.NDArray[np.int64], FloatArray]:
    """The truth indices of the vehicle GNSS's epochs (whole UTC multiples of the period,
    antenna out of the water, the receiver re-acquired) and the antenna's height above
    the sea surface at every truth sample (m)."""
    lx, ly, lz = (float(x) for x in cfg.antenna_lever_arm_m)
    cp = np.cos(truth.pitch)  # the down component of R_nb @ lever, without the 3x3s
    down = -np.sin(truth.pitch) * lx + cp * np.sin(truth.roll) * ly + cp * np.cos(truth.roll) * lz
    height = -(truth.depth + down)
    dry = height >= cfg.min_height_m
    # time since the antenna last came out of the water (inf from the start: a receiver
    # already on when the run starts has its fix)
    surfaced = np.where(dry & ~np.concatenate(([True], dry[:-1])), truth.t, np.nan)
    surfaced[0] = -np.inf
    last = np.fmax.accumulate(np.where(np.isnan(surfaced), -np.inf, surfaced))
    ready = dry & (truth.t - last >= cfg.reacquire_s)
    step_s = 1.0 / cfg.rate_hz
    first = math.ceil(truth.t0_unix / step_s - 1e-9) * step_s - truth.t0_unix
    idx = np.unique(truth.index(np.arange(first, truth.t[-1] + 1e-9, step_s)))
    return idx[ready[idx]], height


def simulate_gnss(truth: Truth, cfg: GnssConfig, rng: np.random.Generator) -> SensorOutput:
    """The vehicle's own GNSS: fixes of its antenna while it is above water."""
    wanted = [x.upper() for x in cfg.sentences]
    bad = sorted(set(wanted) - set(GNSS_SENTENCES))
    if bad or not wanted:
        raise ValueError(f"gnss.sentences: unsupported {bad}; use {', '.join(GNSS_SENTENCES)}")
    if cfg.embed not in GNSS_EMBEDS:
        raise ValueError(f"gnss.embed must be one of {', '.join(GNSS_EMBEDS)}")
    if cfg.embed == "pd0" and set(wanted) - {"GGA", "VTG"}:
        raise ValueError("gnss.sentences: a PD0 (WinRiver) carries only GGA and VTG")
    idx, height = gnss_epochs(truth, cfg)
    n = len(idx)
    t = truth.t[idx]
    lever = np.asarray(cfg.antenna_lever_arm_m, dtype=float)
    noise = np.stack((rng.normal(0, cfg.noise_m, n), rng.normal(0, cfg.noise_m, n),
                      rng.normal(0, cfg.alt_noise_m, n)), axis=-1)
    lat, lon, h = truth.point_geodetic(idx, lever) if n else (t, t, t)
    lat, lon, h = offset_geodetic(lat, lon, h, noise) if n else (t, t, t)
    alt_msl = h - truth.geoid_sep_m
    vel = truth.vel_n[idx, :2] + rng.normal(0, cfg.speed_noise_mps, (n, 2))
    sog = np.hypot(vel[:, 0], vel[:, 1])
    cog = _wrap360(np.degrees(np.arctan2(vel[:, 1], vel[:, 0])))
    t_unix = truth.t0_unix + t
    per_fix = len(wanted)
    t_tx = np.repeat(t + cfg.latency_s, per_fix)
    sig = cfg.noise_m * cfg.gst_scale
    info = {"noise_m": cfg.noise_m, "alt_noise_m": cfg.alt_noise_m, "gst_scale": cfg.gst_scale,
            "hdop": cfg.hdop, "rate_hz": cfg.rate_hz, "embed": cfg.embed,
            "antenna_lever_arm_m": list(cfg.antenna_lever_arm_m), "latency_s": cfg.latency_s,
            "geoid_sep_m": truth.geoid_sep_m, "fixes": n,
            "above_water_s": _runs(truth.t, height >= cfg.min_height_m)}
    rows = [{"t_valid_unix": round(float(tu), 3), "t_tx_unix": round(float(tu + cfg.latency_s), 6),
             "error_n_m": round(float(e[0]), 4), "error_e_m": round(float(e[1]), 4),
             "sigma_h_m": cfg.noise_m, "antenna_height_m": round(float(height[i]), 4)}
            for tu, e, i in zip(t_unix.tolist(), noise, idx.tolist(), strict=True)]
    cols = (t_unix, np.degrees(lat), np.degrees(lon), alt_msl, sog, cog)

    def frames() -> Iterator[tuple[Message, ...]]:
        ant = "vehicle"
        for tu, la, lo, alt, sp, co in _rows(*cols):
            tr = tu + cfg.latency_s
            for sentence in wanted:
                if sentence == "GGA":
                    yield (GnssFix(t_rx=tr, t_valid=tu, lat_deg=la, lon_deg=lo,
                                   quality=cfg.quality, num_sats=cfg.num_sats, hdop=cfg.hdop,
                                   alt_msl_m=alt, geoid_sep_m=truth.geoid_sep_m,
                                   talker=cfg.talker, sentence="GGA", antenna=ant),)
                elif sentence == "RMC":
                    yield (GnssFix(t_rx=tr, t_valid=tu, lat_deg=la, lon_deg=lo,
                                   quality=cfg.quality, talker=cfg.talker, sentence="RMC",
                                   antenna=ant),
                           GnssVelocity(t_rx=tr, t_valid=tu, sog_mps=sp, cog_deg=co,
                                        talker=cfg.talker, sentence="RMC"))
                elif sentence == "VTG":
                    yield (GnssVelocity(t_rx=tr, t_valid=tu, sog_mps=sp, cog_deg=co,
                                        talker=cfg.talker, sentence="VTG"),)
                elif sentence == "GST":
                    yield (GnssErrorStats(t_rx=tr, t_valid=tu, rms_m=round(sig * math.sqrt(2), 3),
                                          sigma_major_m=sig, sigma_minor_m=sig,
                                          orientation_deg=0.0, sigma_lat_m=sig, sigma_lon_m=sig,
                                          sigma_alt_m=cfg.alt_noise_m * cfg.gst_scale,
                                          talker=cfg.talker, antenna=ant),)
                else:
                    yield (TimeOfDay(t_rx=tr, t_valid=tu, utc_unix=tu, talker=cfg.talker),)

    opts: dict[str, Any] = {"latency_s": cfg.latency_s, "antenna": "vehicle"}
    opts.update(cfg.decoder_options)
    return SensorOutput(cfg.port, cfg.driver, t_tx, frames, cfg.latency_s, opts, cfg.serial,
                        info, {"gnss_fixes": rows})


def embed_in_pd0(dvl: SensorOutput, gnss: SensorOutput) -> SensorOutput:
    """The DVL's output with the vehicle GNSS's frames appended to the first PD0 ensemble
    sent after each (WinRiver II's recording); frames after the last ensemble are lost
    (counted in the DVL's info)."""
    t_dvl = dvl.t_tx
    t_g = gnss.t_tx
    slot = np.searchsorted(t_dvl, t_g, side="left")  # the first ensemble at or after it
    lost = int((slot >= len(t_dvl)).sum())
    dvl.info["embedded_gnss"] = {"sentences": int(len(t_g) - lost), "after_last_ensemble": lost}
    make_dvl, make_gnss = dvl.make_frames, gnss.make_frames
    slots = slot.tolist()

    def frames() -> Iterator[tuple[Message, ...]]:
        g_it = iter(zip(slots, make_gnss(), strict=True))
        pending = next(g_it, None)
        for k, msgs in enumerate(make_dvl()):
            extra: list[Message] = []
            while pending is not None and pending[0] == k:
                extra.extend(pending[1])
                pending = next(g_it, None)
            yield (*msgs, *extra) if extra else msgs

    return dataclasses.replace(dvl, make_frames=frames)


# --------------------------------------------------------------------------- USBL


def slant_range(truth: Truth, idx: Any, tp_lever: FloatArray, sx_lever: FloatArray) -> Any:
    """Distance (m) between the vehicle's transponder and the ship's transducer."""
    lat, lon, h = truth.point_geodetic(idx, tp_lever)
    d_n = _ship_rot(truth.ship_heading[idx]) @ sx_lever
    n = np.size(idx)
    s_lat, s_lon, s_h = offset_geodetic(truth.ship_lat[idx], truth.ship_lon[idx],
                                        np.full(n, truth.geoid_sep_m), d_n)
    a = geodetic_to_ecef(lat, lon, h)
    b = geodetic_to_ecef(s_lat, s_lon, s_h)
    return np.linalg.norm(a - b, axis=-1)


def simulate_usbl(truth: Truth, cfg: UsblConfig, rng: np.random.Generator) -> SensorOutput:
    """$PTSAG fixes of the vehicle's transponder (and optionally of the ship)."""
    end = truth.t[-1]
    t_rep = np.arange(cfg.start_s, end + 1e-9, cfg.interval_s)
    until = end if cfg.active_until_s is None else cfg.active_until_s
    t_rep = t_rep[(t_rep >= cfg.active_from_s) & (t_rep <= until)]
    idx_all = truth.index(t_rep)
    m = len(idx_all)
    dropped = rng.random(m) < cfg.dropout_fraction
    dropped |= _in_intervals(truth.t[idx_all], cfg.dropouts)
    outlier_draw = rng.random(m) < cfg.outlier_fraction
    out_mag = rng.uniform(cfg.outlier_min_m, cfg.outlier_max_m, m)
    out_dir = rng.uniform(0.0, 2.0 * math.pi, m)
    z = rng.normal(0.0, 1.0, (m, 3))
    keep = ~dropped
    idx = idx_all[keep]
    n = len(idx)
    outlier = outlier_draw[keep]
    t = truth.t[idx]
    tp = np.asarray(cfg.transponder_lever_arm_m, dtype=float)
    sx = np.asarray(cfg.ship_transducer_lever_arm_m, dtype=float)
    rng_m = slant_range(truth, idx, tp, sx) if n else np.zeros(0)
    sigma_h = np.hypot(cfg.noise_floor_m, cfg.noise_fraction * rng_m)
    sigma_v = np.hypot(cfg.depth_noise_floor_m, cfg.depth_noise_fraction * rng_m)
    for st in cfg.noise_schedule:
        inside = (t >= st.from_s) & (t <= st.until_s)
        sigma_h = np.where(inside, sigma_h * st.factor, sigma_h)
        sigma_v = np.where(inside, sigma_v * st.factor, sigma_v)
    err = np.stack((z[keep, 0] * sigma_h, z[keep, 1] * sigma_h, z[keep, 2] * sigma_v), axis=-1)
    err[outlier, 0] += out_mag[keep][outlier] * np.cos(out_dir[keep][outlier])
    err[outlier, 1] += out_mag[keep][outlier] * np.sin(out_dir[keep][outlier])
    lat_tp, lon_tp, h_tp = truth.point_geodetic(idx, tp) if n else (t, t, t)
    lat_f, lon_f, _ = offset_geodetic(lat_tp, lon_tp, h_tp, err) if n else (t, t, t)
    depth_tp = truth.geoid_sep_m - h_tp
    depth_f = depth_tp + err[:, 2]
    delay = rng_m / cfg.sound_speed_mps + cfg.processing_s
    t_tx = t + delay + cfg.latency_s
    t_unix = truth.t0_unix + t
    fixes: list[dict[str, Any]] = []
    frame_no = 0
    frame_numbers = []
    for k in range(n):
        frame_no += 2 if cfg.ship_lines else 1
        frame_numbers.append(frame_no)
        fixes.append({
            "frame_number": frame_no,
            "t_valid_unix": round(float(t_unix[k]), 3),
            "t_tx_unix": round(float(truth.t0_unix + t_tx[k]), 6),
            "slant_range_m": round(float(rng_m[k]), 4),
            "delay_s": round(float(delay[k]), 6),
            "outlier": bool(outlier[k]),
            "error_n_m": round(float(err[k, 0]), 4),
            "error_e_m": round(float(err[k, 1]), 4),
            "error_d_m": round(float(err[k, 2]), 4),
            "sigma_h_m": round(float(sigma_h[k]), 4),
            "true_lat_deg": round(float(np.degrees(lat_tp[k])), 10),
            "true_lon_deg": round(float(np.degrees(lon_tp[k])), 10),
            "true_depth_m": round(float(depth_tp[k]), 4),
        })
    # ship lines: the ship's transducer position at the interrogation, sent just before
    ship_cols: list[tuple[float, float, float]] = []
    if cfg.ship_lines and n:
        t_ping = t - rng_m / cfg.sound_speed_mps
        sidx = truth.index(t_ping)
        d_n = _ship_rot(truth.ship_heading[sidx]) @ sx
        s_lat, s_lon, _ = offset_geodetic(truth.ship_lat[sidx], truth.ship_lon[sidx],
                                          np.full(n, truth.geoid_sep_m), d_n)
        ship_cols = list(zip((truth.t0_unix + truth.t[sidx]).tolist(),
                             np.degrees(s_lat).tolist(), np.degrees(s_lon).tolist(),
                             strict=True))
        t_tx = np.repeat(t_tx, 2)
    info = {
        "noise_fraction": cfg.noise_fraction, "noise_floor_m": cfg.noise_floor_m,
        "outlier_fraction": cfg.outlier_fraction, "sound_speed_mps": cfg.sound_speed_mps,
        "processing_s": cfg.processing_s, "latency_s": cfg.latency_s,
        **({"noise_schedule": [[st.from_s, st.until_s, st.factor] for st in cfg.noise_schedule]}
           if cfg.noise_schedule else {}),
        "clock_offset_s": cfg.clock_offset_s, "beacon_id": cfg.beacon_id,
        "transponder_lever_arm_m": list(cfg.transponder_lever_arm_m),
        "ship_transducer_lever_arm_m": list(cfg.ship_transducer_lever_arm_m),
        "replies_scheduled": m, "dropped": int(dropped.sum()), "fixes": n,
        "outliers": [f["frame_number"] for f in fixes if f["outlier"]],
    }
    cols = (t_unix.tolist(), np.degrees(lat_f).tolist(), np.degrees(lon_f).tolist(),
            depth_f.tolist(), (truth.t0_unix + t_tx[1::2] if cfg.ship_lines
                               else truth.t0_unix + t_tx).tolist(), frame_numbers)

    if cfg.driver == "kongsberg":
        return _kongsberg_output(truth, cfg, idx, t_unix, lat_f, lon_f, depth_f, rng_m,
                                 sigma_h, t_tx, info, fixes)

    def frames() -> Iterator[tuple[Message, ...]]:
        off = cfg.clock_offset_s
        for k, (tu, la, lo, d, tx, fn) in enumerate(zip(*cols, strict=True)):
            if cfg.ship_lines:
                ts, sla, slo = ship_cols[k]
                yield (UsblFix(t_rx=tx, t_valid=ts + off, frame_number=fn - 1, beacon_id=0,
                               lat_deg=sla, lon_deg=slo, hydrophone_flags=0xF, depth_m=None,
                               depth_validity=0, sensor_depth_m=None),)
            yield (UsblFix(t_rx=tx, t_valid=tu + off, frame_number=fn, beacon_id=cfg.beacon_id,
                           lat_deg=la, lon_deg=lo, hydrophone_flags=0xF, depth_m=max(d, 0.0),
                           depth_validity=1, sensor_depth_m=None),)

    opts: dict[str, Any] = {"latency_s": cfg.latency_s}
    if cfg.driver == "nmea":
        opts.update(gga="usbl", beacon_id=cfg.beacon_id)
    opts.update(cfg.decoder_options)
    return SensorOutput(cfg.port, cfg.driver, t_tx, frames, cfg.latency_s, opts, cfg.serial,
                        info, {"usbl_fixes": fixes})


def _kongsberg_output(truth: Truth, cfg: UsblConfig, idx: Any, t_unix: FloatArray,
                      lat_f: FloatArray, lon_f: FloatArray, depth_f: FloatArray,
                      rng_m: FloatArray, sigma_h: FloatArray, t_tx: FloatArray,
                      info: dict[str, Any], fixes: list[dict[str, Any]]) -> SensorOutput:
    """Kongsberg frames: $PSIMSNS (the ship's heading at the reply) then $PSIMSSB in
    ``cfg.coordinates``, relative positions from the ship's reference point."""
    from drivers.kongsberg import COORDINATES
    from drivers.messages import UsblNorthEast, UsblRelative, UsblShipHeading
    from navd.geodesy import geodetic_to_ned

    kind = COORDINATES[cfg.coordinates][0]
    zone, hemisphere = cfg.utm_zone, cfg.utm_hemisphere or "N"
    n = len(idx)
    s_lat, s_lon = truth.ship_lat[idx], truth.ship_lon[idx]
    s_hdg = truth.ship_heading[idx]
    travel = np.round(rng_m / cfg.sound_speed_mps, 6)
    accuracy = np.round(sigma_h * math.sqrt(2.0), 3)
    name = f"B{cfg.beacon_id:02d}"
    info.update({"coordinates": cfg.coordinates, "utm_zone": zone})
    for f, tt, acc in zip(fixes, travel.tolist(), accuracy.tolist(), strict=True):
        f["travel_time_s"], f["expected_accuracy_m"] = tt, acc
    cols = (t_unix.tolist(), lat_f.tolist(), lon_f.tolist(),
            depth_f.tolist(), s_lat.tolist(), s_lon.tolist(), s_hdg.tolist(), travel.tolist(),
            accuracy.tolist(), (truth.t0_unix + t_tx).tolist())

    def frames() -> Iterator[tuple[Message, ...]]:
        off = cfg.clock_offset_s
        for tu, la, lo, d, sla, slo, hd, tt, acc, tx in zip(*cols, strict=True):
            tv = tu + off
            kw: dict[str, Any] = dict(beacon_name=name, status="A", fix_source="M",
                                      travel_time_s=tt, expected_accuracy_m=acc,
                                      sigma_major_m=acc / math.sqrt(2.0),
                                      sigma_minor_m=acc / math.sqrt(2.0))
            yield (UsblShipHeading(tx, tv, math.degrees(hd) % 360.0, None, beacon_name=name,
                                   transceiver=1, transducer=1, flags=0xA1, time_age_s=0.0,
                                   station="M121"),)
            depth = max(d, 0.0)
            if kind == "utm":
                yield (UsblFix(tx, tv, 0, cfg.beacon_id, math.degrees(la), math.degrees(lo),
                               0xF, depth, 1, None, **kw),)
                continue
            north, east, _ = geodetic_to_ned(la, lo, 0.0, sla, slo, 0.0)
            if kind == "north_east":
                yield (UsblNorthEast(tx, tv, cfg.beacon_id, north, east, depth, **kw),)
                continue
            c, s_ = math.cos(hd), math.sin(hd)
            yield (UsblRelative(tx, tv, None, cfg.beacon_id, c * north + s_ * east,
                                -s_ * north + c * east, 0xF, depth, None, None,
                                relative_to="vessel_reference_point", **kw),)

    opts: dict[str, Any] = {"latency_s": cfg.latency_s}
    if kind == "utm":
        opts["utm_zone"] = zone
        opts["utm_hemisphere"] = hemisphere
    opts.update(cfg.decoder_options)
    return SensorOutput(cfg.port, cfg.driver, np.repeat(t_tx, 2) if n else t_tx, frames,
                        cfg.latency_s, opts, cfg.serial, info, {"usbl_fixes": fixes})


# --------------------------------------------------------------------------- serial line


def uart_chunks(
    lengths: npt.NDArray[np.int64],
    t_tx: FloatArray,
    serial: SerialConfig,
    phase_s: float = 0.0,
) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
    """How a serial port delivers frames of ``lengths`` bytes queued at ``t_tx`` (s).

    The UART sends 10 bits a byte back to back (a frame queued while the previous one is
    still going waits for it); the reader wakes every ``read_interval_s`` (offset
    ``phase_s``) and takes what arrived, at most ``max_read_bytes`` per read. Returns the
    chunk end offsets in the concatenated stream, the chunk read times (s) and the times
    each frame's first byte went on the wire (s).
    """
    b = 10.0 / serial.baud
    lengths = np.asarray(lengths, dtype=np.int64)
    t_tx = np.asarray(t_tx, dtype=float)
    nf = len(lengths)
    if nf == 0:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
    c = np.concatenate(([0], np.cumsum(lengths)[:-1]))  # stream offset of each frame
    start = np.maximum.accumulate(t_tx - b * c) + b * c  # serialised start times
    first = start + b  # first byte complete
    last = start + b * lengths
    dt = serial.read_interval_s
    k0 = np.ceil((first - phase_s) / dt - 1e-9).astype(np.int64)
    k1 = np.ceil((last - phase_s) / dt - 1e-9).astype(np.int64)
    counts = k1 - k0 + 1
    ticks = np.repeat(k0, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts)
                                                                          - counts, counts))
    ticks = np.unique(ticks)
    tt = phase_s + ticks * dt
    f = np.searchsorted(first, tt + 1e-12, side="right") - 1
    got = np.minimum(lengths[f], np.floor((tt - start[f]) / b + 1e-9).astype(np.int64))
    ends = c[f] + got
    ends, keep = np.unique(ends, return_index=True)
    tt = tt[keep]
    # split reads longer than max_read_bytes
    prev = np.concatenate(([0], ends[:-1]))
    size = ends - prev
    nsplit = np.maximum(1, -(-size // serial.max_read_bytes))
    if (nsplit > 1).any():
        rep_prev = np.repeat(prev, nsplit)
        j = np.arange(nsplit.sum()) - np.repeat(np.cumsum(nsplit) - nsplit, nsplit)
        new_ends = np.minimum(rep_prev + (j + 1) * serial.max_read_bytes,
                              np.repeat(ends, nsplit))
        tt = np.repeat(tt, nsplit)
        ends = new_ends
    return ends, tt, start
