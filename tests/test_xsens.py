"""Xsens Xbus / MTData2 driver: real captures against einride's golden files, the frame
conversions (ENU / NED / NWU -> navd NED body), fixed point, framing robustness, encoder."""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import struct
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import drivers
from drivers.messages import ImuSample
from drivers.xsens import (
    MAX_FRAME_LEN,
    XDI_TABLE,
    XsensDecoder,
    encode,
    encode_frame,
    euler_from_matrix,
    euler_from_quat,
    euler_local_to_ned,
    matrix_local_to_ned,
    quat_local_to_ned,
    quat_to_matrix,
    utc_to_unix,
)
from tests.upstream import upstream

CAPTURES = ("testdata_1", "testdata_5")
SETTINGS = settings(max_examples=150, deadline=None)


def capture(name: str) -> bytes:
    return (upstream(f"xbus/{name}") / "output.bin").read_bytes()


def decode_all(data: bytes, t: float = 100.0, **opts: Any) -> tuple[list[Any], XsensDecoder]:
    dec = XsensDecoder(**opts)
    return dec.feed(data, t), dec


def no_internal_errors(dec: XsensDecoder) -> bool:
    return not any(k.startswith("internal") for k in dec.stats.reasons)


def scan_frames(data: bytes) -> list[tuple[int, int, int]]:
    """Independent Xbus scan (checksum over BID..CS): (offset, MID, frame length)."""
    found = []
    i = 0
    while i + 5 <= len(data):
        if data[i] == 0xFA and data[i + 1] == 0xFF:
            n, h = data[i + 3], 4
            if n == 0xFF:
                n, h = int.from_bytes(data[i + 4 : i + 6], "big"), 6
            end = i + h + n + 1
            if end <= len(data) and sum(data[i + 1 : end]) % 256 == 0:
                found.append((i, data[i + 2], end - i))
                i = end
                continue
        i += 1
    return found


# --------------------------------------------------------------------------- real captures


@pytest.mark.parametrize("name", CAPTURES)
def test_capture_every_frame_decoded(name: str) -> None:
    data = capture(name)
    frames = scan_frames(data)
    assert len(frames) == 100 and all(mid == 0x36 for _, mid, _ in frames)
    assert sum(n for _, _, n in frames) == len(data)  # nothing between frames
    out, dec = decode_all(data)
    assert len(out) == 100 and all(isinstance(m, ImuSample) for m in out)
    s = dec.stats
    assert (s.frames, s.messages, s.checksum_errors, s.discarded_bytes) == (100, 100, 0, 0)
    assert s.unknown_records == 0 and s.parse_errors == 0 and len(dec.buf) == 0
    # packet counter runs on by one over every frame; SampleTimeFine is 10 kHz ticks: +100
    # per 100 Hz inertial frame (some step 50: the 400 Hz SDI clock), while a GNSS-only
    # frame carries the earlier time of its PVT epoch (capture fact: not monotonic)
    pcs = [m.packet_counter for m in out]
    assert pcs == list(range(pcs[0], pcs[0] + 100))
    gnss = {"GnssPvtData", "GnssSatInfo"}
    stf = [m.sample_time_fine for m in out if not gnss & set(m.reported)]
    assert {b - a for a, b in itertools.pairwise(stf)} <= {50, 100}
    assert len(stf) < 100


_GOLDEN_NAMES = {"UTCTime": "UtcTime", "PositionECEF": "PositionEcef",
                 "GNSSPVTData": "GnssPvtData", "GNSSSatInfo": "GnssSatInfo"}  # fmt: skip
_PVT = struct.Struct(">IHBBBBBBIiBBBBiiiiIIiiiiiIIiHHHHHHH")  # Xsens GnssPvtData, 94 bytes


def read_golden(path: Path) -> list[list[tuple[str, str, list[tuple[str, str]]]]]:
    """einride ``output.golden``: frames separated by blank lines; per packet a ``Name(args):``
    line then indented ``key:value`` or bare ``value`` lines."""
    frames: list[list[tuple[str, str, list[tuple[str, str]]]]] = [[]]
    for line in path.read_text().splitlines():
        if not line.strip():
            if frames[-1]:
                frames.append([])
        elif not line.startswith(" "):
            head = line.rstrip(":")
            name, _, args = head.partition("(")
            frames[-1].append((_GOLDEN_NAMES.get(name, name), args.rstrip(")"), []))
        else:
            kv = re.fullmatch(r"([A-Za-z]\w*):(.*)", line.strip())
            frames[-1][-1][2].append((kv[1], kv[2]) if kv else ("", line.strip()))
    return [f for f in frames if f]


def golden_utc(text: str) -> tuple[int, ...]:
    date, _, frac = text.rstrip("Z").partition(".")
    d = datetime.fromisoformat(date)
    ns = round(float("0." + frac) * 1e9) if frac else 0
    return (ns, d.year, d.month, d.day, d.hour, d.minute, d.second)


@pytest.mark.parametrize("name", CAPTURES)
def test_capture_matches_einride_golden(name: str) -> None:
    golden = read_golden(upstream(f"xbus/{name}") / "output.golden")
    out, _ = decode_all(capture(name))
    assert len(golden) == len(out) == 100
    checked = 0
    for m, g in zip(out, golden, strict=True):
        assert list(m.reported) == [p[0] for p in g]  # same packets, same (wire) order
        for pname, args, fields in g:
            rep = m.reported[pname]
            vals = [v for _, v in fields]
            if pname == "UtcTime":
                assert rep[:7] == golden_utc(vals[0])
                ns, y, mo, d, h, mi, s = rep[:7]
                want = datetime(y, mo, d, h, mi, s, tzinfo=UTC).timestamp() + ns * 1e-9
                assert m.utc_unix == pytest.approx(want, abs=1e-6)
            elif pname == "StatusWord":
                assert rep == (int(vals[0], 2),) and m.status_word == rep[0]
            elif pname == "GnssPvtData":
                raw = _PVT.unpack(rep[0])
                assert [str(v) for v in raw] == vals
            elif pname == "GnssSatInfo":
                itow, nsv, r1, r2, r3 = struct.unpack_from(">IBBBB", rep[0])
                assert [str(v) for v in (itow, nsv, r1, r2, r3)] == vals
            elif "Float32" in args or pname in ("Temperature",):
                assert len(rep) == len(vals) == XDI_TABLE[_xdi(pname)][1]
                for got, want_s in zip(rep, vals, strict=True):
                    assert np.float32(got) == got  # a float32 value, exactly as on the wire
                    assert np.float32(float(want_s)) == np.float32(got), (pname, got, want_s)
            else:  # integers
                assert rep == tuple(int(v) for v in vals), pname
            checked += 1
    assert checked > 900


def _xdi(name: str) -> int:
    return next(k for k, v in XDI_TABLE.items() if v[0] == name)


def test_capture_utc_clock() -> None:
    out, dec = decode_all(capture("testdata_1"), t=5.0, clock="utc", latency_s=0.25)
    assert all(m.t_valid == m.utc_unix for m in out)
    assert out[0].utc_unix == pytest.approx(
        datetime(2019, 1, 20, 13, 47, 24, 121900, tzinfo=UTC).timestamp(), abs=1e-6
    )
    assert "xbus.utc_fallback" not in dec.stats.reasons
    out, _ = decode_all(capture("testdata_1"), t=5.0, latency_s=0.25)
    assert all(m.t_valid == 4.75 and m.t_rx == 5.0 for m in out)


def test_utc_not_valid_flag_falls_back() -> None:
    frame = encode(ImuSample(0.0, 0.0, reported={"UtcTime": (5, 2019, 1, 20, 13, 47, 24, 0x03)}))
    (m,), dec = decode_all(frame, t=7.0, clock="utc", latency_s=1.0)
    assert m.utc_unix is None and m.t_valid == 6.0
    assert m.reported["UtcTime"] == (5, 2019, 1, 20, 13, 47, 24, 0x03)
    assert dec.stats.reasons["xbus.utc_fallback"] == 1
    # out-of-range fields: None, never a made-up time
    assert utc_to_unix((0, 2019, 2, 29, 0, 0, 0, 0x07)) is None
    assert utc_to_unix((0, 2020, 2, 29, 0, 0, 0, 0x07)) is not None
    assert utc_to_unix((10**9, 2020, 1, 1, 0, 0, 0, 0x07)) is None


def test_capture_reencodes_byte_exact() -> None:
    for name in CAPTURES:
        data = capture(name)
        out, _ = decode_all(data)
        assert b"".join(encode(m) for m in out) == data
        again, _ = decode_all(b"".join(encode(m) for m in out))
        assert again == out


def test_capture_testdata_1_in_navd_frame() -> None:
    out, _ = decode_all(capture("testdata_1"))
    m = out[1]  # first frame with EulerAngles: roll -99.46, pitch 0.133, yaw -179.19 (ENU)
    r, p, y = m.reported["EulerAngles"]
    assert (m.roll_deg, m.pitch_deg) == (r, -p)
    assert m.heading_deg == pytest.approx(90.0 - y)  # 269.19: the MT's x axis points west
    ax, ay, az = m.reported["Acceleration"]
    assert m.accel_body_mps2 == (ax, -ay, -az)
    assert m.rate_body_radps == tuple(
        s * v for s, v in zip((1, -1, -1), m.reported["RateOfTurn"], strict=True)
    )
    assert m.quat_nb is None and m.reported_frame == "ENU"
    # physics: the MT is at rest, so the specific force in navd body axes is R_nb^T (0,0,-g)
    n = 0
    for m in out:
        if m.roll_deg is None or m.accel_body_mps2 is None:
            continue
        rnb = euler_matrix(m.roll_deg, m.pitch_deg, m.heading_deg)
        f = rnb.T @ np.array([0.0, 0.0, -9.81])
        assert np.allclose(f, m.accel_body_mps2, atol=0.35), (f, m.accel_body_mps2)
        n += 1
    assert n > 90


def test_capture_testdata_5_quaternion_and_matrix_agree() -> None:
    out, _ = decode_all(capture("testdata_5"))
    n = 0
    for m in out:
        if "Quaternion" not in m.reported:
            assert m.quat_nb is None and m.heading_deg is None
            continue
        assert m.reported_frame == "ENU"
        rnb = np.array(matrix_local_to_ned(m.reported["RotationMatrix"], "ENU"))
        assert np.allclose(np.array(quat_to_matrix(m.quat_nb)), rnb, atol=2e-6)
        assert euler_from_matrix(rnb.tolist()) == pytest.approx(
            (m.roll_deg, m.pitch_deg, m.heading_deg), abs=2e-4
        )
        assert m.quat_nb[0] >= 0 and math.isclose(np.linalg.norm(m.quat_nb), 1, abs_tol=1e-6)
        # free acceleration ENU -> NED
        fe, fn, fu = m.reported["FreeAcceleration"]
        assert m.free_accel_ned_mps2 == (fn, fe, -fu)
        n += 1
    assert n == 92


def test_outputconfig_frames_counted_and_skipped() -> None:
    for name in CAPTURES:
        cfg = (upstream(f"xbus/{name}") / "outputconfig.bin").read_bytes()
        # the .bin is the SetOutputConfiguration DATA field only (XDI u16, rate u16 pairs):
        # unframed it is garbage, framed it is a MID 0xC0 frame; neither gives a sample
        out, dec = decode_all(cfg)
        assert out == [] and dec.stats.frames == 0
        framed = encode_frame(0xC0, cfg)
        out, dec = decode_all(framed + capture(name) + framed)
        assert len(out) == 100
        assert dec.stats.frames == 102 and dec.stats.reasons["xbus.mid_C0"] == 2
        # and the configuration names the same outputs as XDI_TABLE (cross-check)
        golden = read_golden(upstream(f"xbus/{name}") / "outputconfig.golden")
        pairs = [struct.unpack_from(">HH", cfg, k) for k in range(0, len(cfg), 4)]
        (gcfg,) = golden
        assert [XDI_TABLE[x & 0xFFF0][0] for x, _ in pairs] == [g[0] for g in gcfg]
        rates = [g[2][0][1] for g in gcfg]
        assert [r for _, r in pairs] == [0xFFFF if v == "Max" else int(v[:-3]) for v in rates]


def test_other_mids_counted_between_samples() -> None:
    data = capture("testdata_1")
    ack = encode_frame(0x31, b"")
    assert ack == bytes.fromhex("FAFF3100D0")  # GoToConfigAck, checksum by hand
    err = encode_frame(0x42, b"\x04")
    cut = scan_frames(data)[1][0]
    out, dec = decode_all(ack + data[:cut] + err + data[cut:] + ack)
    assert len(out) == 100
    assert dec.stats.reasons["xbus.mid_31"] == 2 and dec.stats.reasons["xbus.mid_42"] == 1
    assert dec.stats.reasons["xbus.error_04"] == 1 and dec.stats.frames == 103


# --------------------------------------------------------------------------- fixed point


def mtdata2(*packets: tuple[int, bytes]) -> bytes:
    payload = b"".join(struct.pack(">HB", x, len(d)) + d for x, d in packets)
    return encode_frame(0x36, payload)


def test_fixed_point_worked_examples() -> None:
    (m,), _ = decode_all(mtdata2((0x2031, bytes.fromhex("F9C3C608") * 3)))
    r = m.reported["EulerAngles"]
    assert r[0] == -0x063C39F8 / 2**20 and r[0] == pytest.approx(-99.764, abs=5e-4)
    (m,), _ = decode_all(mtdata2((0x2032, bytes.fromhex("7AD50000FF9C") * 3)))
    r = m.reported["EulerAngles"]
    assert r[0] == -100 + 0x7AD50000 / 2**32 and r[0] == pytest.approx(-99.52018, abs=1e-5)
    (m,), _ = decode_all(mtdata2((0x2033, struct.pack(">3d", 1.25, -2.5, 170.0))))
    assert m.reported["EulerAngles"] == (1.25, -2.5, 170.0)
    assert (m.roll_deg, m.pitch_deg, m.heading_deg) == (1.25, 2.5, 280.0)


def test_xdi_bits_masked_before_dispatch() -> None:
    e = struct.pack(">3f", 10.0, 20.0, 30.0)
    for bits, frame in ((0x0, "ENU"), (0x4, "NED"), (0x8, "NWU")):
        (m,), _ = decode_all(mtdata2((0x2030 | bits, e), (0x4020 | bits, e)))
        assert m.reported_frame == frame and m.reported["EulerAngles"] == (10.0, 20.0, 30.0)
        assert m.accel_body_mps2 == (10.0, -20.0, -30.0)  # sensor frame whatever the bits
    # 0xC coordinate bits are not defined: an unknown packet, skipped and counted
    (m,), dec = decode_all(mtdata2((0x203C, e), (0x1020, b"\x00\x07")))
    assert m.roll_deg is None and m.packet_counter == 7 and dec.stats.unknown_records == 1


# --------------------------------------------------------------------------- frame conversions


def rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return rz(math.radians(yaw)) @ ry(math.radians(pitch)) @ rx(math.radians(roll))


P = {  # v_NED = P_L v_L
    "ENU": np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1]]),
    "NED": np.eye(3),
    "NWU": np.diag([1, -1, -1]),
}
D = np.diag([1, -1, -1])  # navd body (fwd, stbd, down) <-> Xsens sensor (fwd, left, up)


def zyx(r: np.ndarray) -> tuple[float, float, float]:
    return (
        math.degrees(math.atan2(r[2, 1], r[2, 2])),
        math.degrees(math.asin(max(-1.0, min(1.0, -r[2, 0])))),
        math.degrees(math.atan2(r[1, 0], r[0, 0])),
    )


def mat_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """Independent matrix -> quaternion via the eigenvector method (Bar-Itzhack)."""
    k = (
        np.array(
            [
                [
                    r[0, 0] - r[1, 1] - r[2, 2],
                    r[1, 0] + r[0, 1],
                    r[2, 0] + r[0, 2],
                    r[2, 1] - r[1, 2],
                ],
                [
                    r[1, 0] + r[0, 1],
                    r[1, 1] - r[0, 0] - r[2, 2],
                    r[2, 1] + r[1, 2],
                    r[0, 2] - r[2, 0],
                ],
                [
                    r[2, 0] + r[0, 2],
                    r[2, 1] + r[1, 2],
                    r[2, 2] - r[0, 0] - r[1, 1],
                    r[1, 0] - r[0, 1],
                ],
                [
                    r[2, 1] - r[1, 2],
                    r[0, 2] - r[2, 0],
                    r[1, 0] - r[0, 1],
                    r[0, 0] + r[1, 1] + r[2, 2],
                ],
            ]
        )
        / 3.0
    )
    w, v = np.linalg.eigh(k)
    x, y, z, q0 = v[:, np.argmax(w)]
    q = (q0, x, y, z)
    return q if q0 >= 0 else (-q0, -x, -y, -z)


def ang_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


attitudes = st.tuples(
    st.floats(-179.0, 179.0), st.floats(-85.0, 85.0), st.floats(0.0, 359.9)
)  # roll, pitch, heading (navd), away from the gimbal lock


@SETTINGS
@given(attitudes)
def test_same_attitude_in_every_local_frame_gives_same_navd_angles(rph: tuple) -> None:
    roll, pitch, heading = rph
    rnb = euler_matrix(roll, pitch, heading)
    for frame, pl in P.items():
        r_ls = pl.T @ rnb @ D  # what the MT reports in this frame (independent construction)
        e = zyx(r_ls)
        q = mat_quat(r_ls)
        colmajor = struct.pack(">9f", *r_ls.T.reshape(-1))
        frm = mtdata2(
            (0x2033 | {"ENU": 0, "NED": 4, "NWU": 8}[frame], struct.pack(">3d", *e)),
        )
        (m,), _ = decode_all(frm)
        assert m.reported_frame == frame
        assert m.roll_deg == pytest.approx(roll, abs=1e-9)
        assert m.pitch_deg == pytest.approx(pitch, abs=1e-9)
        assert ang_diff(m.heading_deg, heading) < 1e-9 and 0 <= m.heading_deg < 360
        # the quaternion and the rotation matrix give the same attitude
        qnb = quat_local_to_ned(q, frame)
        assert np.allclose(quat_to_matrix(qnb), rnb, atol=1e-9)
        got = euler_from_quat(qnb)
        assert got[:2] == pytest.approx((roll, pitch), abs=1e-6)
        assert ang_diff(got[2], heading) < 1e-6
        cm = struct.unpack(">9f", colmajor)
        assert np.allclose(matrix_local_to_ned(cm, frame), rnb, atol=1e-6)


@SETTINGS
@given(st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(v * v for v in q) > 0.01))
def test_quaternion_maps_are_p_r_d(q4: tuple) -> None:
    q = np.array(q4) / np.linalg.norm(q4)
    r_ls = np.array(quat_to_matrix(q))
    for frame, pl in P.items():
        qnb = quat_local_to_ned(q, frame)
        assert qnb[0] >= 0
        assert np.allclose(quat_to_matrix(qnb), pl @ r_ls @ D, atol=1e-12)
        # Euler: the vendor angles of the same rotation convert to the same navd angles
        e_nb = euler_local_to_ned(zyx(r_ls), frame)
        want = zyx(pl @ r_ls @ D)
        if abs(want[1]) < 89:
            assert ang_diff(e_nb[0], want[0]) < 1e-9
            assert e_nb[1] == pytest.approx(want[1], abs=1e-9)
            assert ang_diff(e_nb[2], want[2]) < 1e-9


def test_level_heading_and_sign_examples() -> None:
    cases = [  # frame, vendor (roll, pitch, yaw) -> navd (roll, pitch, heading)
        ("ENU", (0, 0, 0), (0, 0, 90)),  # x east
        ("ENU", (0, 0, 90), (0, 0, 0)),  # x north
        ("ENU", (0, 0, -135), (0, 0, 225)),
        ("ENU", (10, 0, 90), (10, 0, 0)),  # left side up = starboard down = +roll
        ("ENU", (0, 10, 90), (0, -10, 0)),  # +pitch about y-left = nose down
        ("NED", (180, 0, 45), (0, 0, 45)),  # a level MT in NED mode reads roll 180
        ("NED", (-170, 5, -30), (10, 5, 330)),
        ("NWU", (0, 0, 90), (0, 0, 270)),  # x west
        ("NWU", (10, 10, 0), (10, -10, 0)),
    ]
    for frame, vendor, navd in cases:
        got = euler_local_to_ned(vendor, frame)
        assert got == pytest.approx(navd, abs=1e-12), (frame, vendor)
        # physics: gravity seen by the accelerometer, via the vendor and via navd angles
        f_s = euler_matrix(*vendor).T @ (P[frame].T @ np.array([0.0, 0.0, -9.81]))
        f_b = euler_matrix(*navd).T @ np.array([0.0, 0.0, -9.81])
        assert np.allclose(D @ f_s, f_b, atol=1e-12)


def test_vector_conversions() -> None:
    v = struct.pack(">3f", 1.0, 2.0, 3.0)
    want = {"ENU": (2.0, 1.0, -3.0), "NED": (1.0, 2.0, 3.0), "NWU": (1.0, -2.0, -3.0)}
    for bits, frame in ((0, "ENU"), (4, "NED"), (8, "NWU")):
        (m,), _ = decode_all(
            mtdata2(
                (0x4030 | bits, v),
                (0x8020, v),
                (0x4010, v),
                (0x8030, struct.pack(">4f", 1.0, 0.1, 0.2, 0.3)),
            )
        )
        assert m.free_accel_ned_mps2 == want[frame]
        assert m.rate_body_radps == m.delta_v_body_mps == (1.0, -2.0, -3.0)
        assert m.delta_q == (1.0, np.float32(0.1), -np.float32(0.2), -np.float32(0.3))


# --------------------------------------------------------------------------- encoder


# wire resolution per precision: angle (deg) and quaternion component tolerances of the
# round trip. Sign flips / axis swaps are exact; Euler offsets (90 - yaw, roll + 180) round
# once more, the ENU quaternion map mixes two components with 1/sqrt(2) (not exact in
# binary): its error is up to sqrt(2) half-steps of the wire.
ANGLE_TOL = {"float32": 3e-5, "fp1220": 1e-6, "fp1632": 1e-9, "float64": 1e-12}
QUAT_TOL = {"float32": 1e-7, "fp1220": 7e-7, "fp1632": 1e-9, "float64": 1e-15}
PRECS = sorted(ANGLE_TOL)


def exact_value(prec: str, lim: float = 100.0) -> st.SearchStrategy[float]:
    if prec == "float32":
        return st.floats(-lim, lim, width=32)
    if prec == "fp1220":
        return st.integers(int(-lim * 2**20), int(lim * 2**20)).map(lambda i: i / 2**20)
    if prec == "fp1632":
        return st.integers(int(-lim * 2**32), int(lim * 2**32)).map(lambda i: i / 2**32)
    return st.floats(-lim, lim)


@st.composite
def samples(draw: st.DrawFn, prec: str) -> ImuSample:
    def opt(s: st.SearchStrategy[Any]) -> Any:
        return draw(st.one_of(st.none(), s))

    vec = st.tuples(*[exact_value(prec)] * 3)
    q = draw(st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(v * v for v in q) > 0.01))
    nq = math.sqrt(sum(v * v for v in q))
    quat = tuple(abs(v) / nq if k == 0 else v / nq for k, v in enumerate(q))
    assume(quat[0] > 1e-3)
    att = draw(st.one_of(st.none(), attitudes))
    return ImuSample(
        t_rx=1.0,
        t_valid=1.0,
        packet_counter=opt(st.integers(0, 0xFFFF)),
        sample_time_fine=opt(st.integers(0, 0xFFFFFFFF)),
        utc_unix=opt(st.integers(0, 4 * 10**18).map(lambda ns: ns // 10**9 + (ns % 10**9) * 1e-9)),
        roll_deg=None if att is None else att[0],
        pitch_deg=None if att is None else att[1],
        heading_deg=None if att is None else att[2],
        quat_nb=draw(st.one_of(st.none(), st.just(quat))),
        rate_body_radps=opt(vec),
        accel_body_mps2=opt(vec),
        free_accel_ned_mps2=opt(vec),
        delta_v_body_mps=opt(vec),
        delta_q=opt(st.tuples(*[exact_value(prec, 1.0)] * 4)),
        status_word=opt(st.integers(0, 0xFFFFFFFF)),
    )


@st.composite
def sample_and_options(draw: st.DrawFn) -> tuple[ImuSample, str, str]:
    prec = draw(st.sampled_from(PRECS))
    return draw(samples(prec)), prec, draw(st.sampled_from(["ENU", "NED", "NWU"]))


EXACT_FIELDS = (
    "packet_counter",
    "sample_time_fine",
    "status_word",
    "rate_body_radps",
    "accel_body_mps2",
    "free_accel_ned_mps2",
    "delta_v_body_mps",
    "delta_q",
)


@SETTINGS
@given(sample_and_options())
def test_round_trip_per_precision_and_frame(case: tuple[ImuSample, str, str]) -> None:
    m, prec, frame = case
    data = encode(m, precision=prec, frame=frame)
    (got,), dec = decode_all(data, t=1.0)
    assert dec.stats.frames == 1 and dec.stats.discarded_bytes == 0
    # sign flips and axis swaps are exact for wire-representable values
    for f in EXACT_FIELDS:
        assert getattr(got, f) == getattr(m, f), f
    if m.utc_unix is not None:
        assert got.utc_unix == pytest.approx(m.utc_unix, abs=1e-6)
    else:
        assert got.utc_unix is None
    tol = ANGLE_TOL[prec]
    if m.roll_deg is not None and m.heading_deg is not None:
        assert got.roll_deg is not None and got.heading_deg is not None
        assert ang_diff(got.roll_deg, m.roll_deg) <= tol
        assert got.pitch_deg == pytest.approx(m.pitch_deg, abs=tol)
        assert ang_diff(got.heading_deg, m.heading_deg) <= tol
        assert 0.0 <= got.heading_deg < 360.0 and -180.0 < got.roll_deg <= 180.0
    if m.quat_nb is not None:
        qtol = 0.0 if frame != "ENU" and prec == "float64" else QUAT_TOL[prec]
        assert got.quat_nb == pytest.approx(m.quat_nb, abs=qtol)
    assert got.reported_frame == (frame if m.roll_deg is not None or m.quat_nb is not None
                                  or m.free_accel_ned_mps2 is not None else None)  # fmt: skip
    # a decoded sample re-encodes to the same bytes and decodes to itself, exactly
    assert encode(got, precision=prec) == data
    (again,), _ = decode_all(encode(got, precision=prec), t=1.0)
    assert again == got


def test_round_trip_float32_exact_after_cast() -> None:
    m = ImuSample(
        3.0, 3.0, packet_counter=1, rate_body_radps=(0.1, 0.2, 0.3), roll_deg=1.0,
        pitch_deg=2.0, heading_deg=0.1,
    )  # fmt: skip
    (got,), _ = decode_all(encode(m), t=3.0)
    assert got.rate_body_radps == tuple(float(np.float32(v)) for v in (0.1, 0.2, 0.3))
    assert got.heading_deg == pytest.approx(0.1, abs=1e-5)


def test_encoder_options_and_errors() -> None:
    m = ImuSample(0.0, 0.0, packet_counter=3, accel_body_mps2=(1.0, 2.0, 3.0))
    assert encode(m) == mtdata2((0x1020, b"\x00\x03"), (0x4020, struct.pack(">3f", 1, -2, -3)))
    assert encode(m, outputs=["Acceleration"]) == mtdata2((0x4020, struct.pack(">3f", 1, -2, -3)))
    fp = encode(m, precision="fp1220", outputs=["Acceleration"])
    assert fp == mtdata2((0x4021, struct.pack(">3i", 2**20, -2 * 2**20, -3 * 2**20)))
    with pytest.raises(ValueError, match=r"precision must be one of \['float32', 'float64',"):
        encode(m, precision="float16")
    with pytest.raises(ValueError, match=r"frame must be one of \['ENU', 'NED', 'NWU'\], got"):
        encode(m, frame="XYZ")
    with pytest.raises(ValueError, match=r"unknown MTData2 output 'NoSuchThing'"):
        encode(m, outputs=["NoSuchThing"])
    with pytest.raises(ValueError, match=r"5000\.0 is outside the FP12\.20 range"):
        encode(dataclasses.replace(m, accel_body_mps2=(5000.0, 0.0, 0.0)), precision="fp1220")
    with pytest.raises(ValueError, match=r"cannot encode PacketCounter \(70000,\): 'H'"):
        encode(dataclasses.replace(m, packet_counter=70000))
    with pytest.raises(ValueError, match=r"clock must be one of rx, utc, sample_time_fine,"):
        XsensDecoder(clock="gps")
    assert isinstance(drivers.make_decoder("xsens_mtdata2"), XsensDecoder)


def test_extended_length_frames() -> None:
    m = ImuSample(
        0.0, 0.0, packet_counter=9, roll_deg=1.0, pitch_deg=2.0, heading_deg=3.0,
        quat_nb=(1.0, 0.0, 0.0, 0.0), rate_body_radps=(1.0, 2.0, 3.0),
        accel_body_mps2=(1.0, 2.0, 3.0), free_accel_ned_mps2=(1.0, 2.0, 3.0),
        delta_v_body_mps=(1.0, 2.0, 3.0), delta_q=(1.0, 0.0, 0.0, 0.0),
    )  # fmt: skip
    outs = [*DEFAULT_OUTPUTS_ALL, "RotationMatrix"]
    data = encode(m, precision="float64", outputs=outs)
    assert data[3] == 0xFF and int.from_bytes(data[4:6], "big") == len(data) - 7 > 254
    (got,), dec = decode_all(data)
    assert got.packet_counter == 9 and got.quat_nb == pytest.approx((1, 0, 0, 0), abs=1e-15)
    assert "RotationMatrix" in got.reported and dec.stats.frames == 1
    # limits: 2048 data bytes is the largest frame
    assert len(encode_frame(0x36, bytes(2048))) == MAX_FRAME_LEN
    with pytest.raises(ValueError, match=r"Xbus data of 2049 bytes exceeds the 2048\-byte"):
        encode_frame(0x36, bytes(2049))
    big = encode_frame(0x40, bytes(2048))
    (out, dec) = decode_all(big + data)
    assert len(out) == 1 and dec.stats.frames == 2


DEFAULT_OUTPUTS_ALL = ["PacketCounter", "EulerAngles", "Quaternion", "RateOfTurn",
                       "Acceleration", "FreeAcceleration", "DeltaV", "DeltaQ"]  # fmt: skip


def test_impossible_extended_lengths_resync() -> None:
    data = capture("testdata_1")
    for bad in (b"\xfa\xff\x36\xff\x08\x01", b"\xfa\xff\x36\xff\x00\x10"):  # 2049, 16 (<255)
        out, dec = decode_all(bad + data)
        assert len(out) == 100 and dec.stats.length_errors == 1
        assert dec.stats.discarded_bytes == len(bad)


def test_false_sync_waits_at_most_one_max_frame() -> None:
    data = capture("testdata_1")
    dec = XsensDecoder()
    out = dec.feed(b"\xfa\xff\x36\xff\x08\x00", 1.0)  # claims 2048 bytes
    for k in range(0, len(data), 100):
        out += dec.feed(data[k : k + 100], 2.0)
        assert len(dec.buf) <= MAX_FRAME_LEN
    assert len(out) == 100 and dec.stats.checksum_errors >= 1


def test_t_rx_is_first_byte_arrival() -> None:
    data = capture("testdata_1")
    dec = XsensDecoder(latency_s=0.5)
    assert dec.feed(data[:10], 1.0) == []
    (m,) = dec.feed(data[10:143], 2.0)
    assert (m.t_rx, m.t_valid) == (1.0, 0.5)


def test_bad_packets_inside_good_frames() -> None:
    e = struct.pack(">3f", 1.0, 2.0, 3.0)
    # unknown XDI skipped and counted, the rest still decoded
    (m,), dec = decode_all(mtdata2((0x9990, b"xyz"), (0x4020, e)))
    assert m.accel_body_mps2 == (1.0, -2.0, -3.0) and dec.stats.unknown_records == 1
    assert dec.stats.reasons["xbus.xdi_9990"] == 1
    # wrong size for the type: counted, packet skipped
    (m,), dec = decode_all(mtdata2((0x4020, e[:8]), (0x1020, b"\x00\x01")))
    assert m.accel_body_mps2 is None and m.packet_counter == 1 and dec.stats.parse_errors == 1
    # NaN / inf: None in the navd field, kept as reported, counted
    nan = struct.pack(">3f", float("nan"), 0.0, 0.0)
    (m,), dec = decode_all(mtdata2((0x2030, nan), (0x8020, struct.pack(">3f", math.inf, 0, 0))))
    assert m.roll_deg is None and m.rate_body_radps is None and dec.stats.invalid_values == 2
    assert math.isnan(m.reported["EulerAngles"][0])
    # packets that do not tile the payload: a false sync, no sample, one byte on
    bad = encode_frame(0x36, struct.pack(">HB", 0x4020, 12) + e[:6])
    out, dec = decode_all(bad + capture("testdata_1"))
    assert len(out) == 100 and dec.stats.parse_errors == 1
    assert dec.stats.discarded_bytes == len(bad)


# --------------------------------------------------------------------------- robustness


def split(data: bytes, cuts: list[int]) -> list[tuple[int, bytes]]:
    cuts = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [(a, data[a:b]) for a, b in itertools.pairwise(cuts) if b > a]


def feed_chunks(chunks: list[tuple[int, bytes]]) -> tuple[list[Any], XsensDecoder]:
    dec = XsensDecoder()
    out: list[Any] = []
    for off, chunk in chunks:
        out += dec.feed(chunk, float(off))
    return out, dec


@SETTINGS
@given(st.sampled_from(CAPTURES), st.lists(st.integers(0, 20000), max_size=40))
def test_chunking_invariance_on_captures(name: str, cuts: list[int]) -> None:
    data = capture(name)
    ref, _ = decode_all(data, t=0.0)
    chunks = split(data, cuts)
    out, dec = feed_chunks(chunks)
    starts = [o for o, _, _ in scan_frames(data)]
    offs = [o for o, _ in chunks]
    assert len(out) == len(ref) == 100
    for m, r, s in zip(out, ref, starts, strict=True):
        t = float(max(o for o in offs if o <= s))  # chunk holding the frame's first byte
        assert m == dataclasses.replace(r, t_rx=t, t_valid=t)
    assert dec.stats.discarded_bytes == 0 and len(dec.buf) == 0


@SETTINGS
@given(
    st.sampled_from(CAPTURES),
    st.lists(st.binary(max_size=300).map(lambda b: b.replace(b"\xfa", b"\x00")), max_size=12),
    st.lists(st.integers(0, 20000), max_size=10),
)
def test_garbage_between_frames_recovered(name: str, garbage: list[bytes], cuts: list[int]) -> None:
    data = capture(name)
    frames = [data[o : o + n] for o, _, n in scan_frames(data)]
    ref, _ = decode_all(data, t=0.0)
    stream = b""
    for k, f in enumerate(frames):
        stream += (garbage[k % len(garbage)] if garbage and k % 9 == 0 else b"") + f
    out, dec = feed_chunks([(0, c) for _, c in split(stream, cuts)])
    assert [dataclasses.replace(m, t_rx=0.0, t_valid=0.0) for m in out] == ref
    assert dec.stats.discarded_bytes == len(stream) - len(data)
    assert no_internal_errors(dec)


@SETTINGS
@given(st.binary(max_size=3000), st.lists(st.integers(0, 3000), max_size=20))
def test_random_bytes_never_raise(data: bytes, cuts: list[int]) -> None:
    a, da = feed_chunks(split(data, cuts))
    b, db = decode_all(data, t=0.0)
    assert no_internal_errors(da) and no_internal_errors(db)
    assert [dataclasses.replace(m, t_rx=0.0, t_valid=0.0) for m in a] == b
    assert len(da.buf) <= MAX_FRAME_LEN


@SETTINGS
@given(st.binary(min_size=1, max_size=400), st.sampled_from([0x00, 0x04, 0x08]))
def test_random_mtdata2_payload_never_raises(payload: bytes, bits: int) -> None:
    # checksum-valid frames with random packet contents: the parser is the only guard
    frame = encode_frame(0x36, payload[:2048])
    good = mtdata2((0x2030 | bits, payload[:12].ljust(12, b"\0")))
    # a 0xFA inside the random payload is a false preamble whose length byte may claim the
    # next frame too; a maximal frame of padding makes the decoder judge it (checksum)
    out, dec = decode_all(frame + good + bytes(MAX_FRAME_LEN))
    assert no_internal_errors(dec) and len(out) <= 2
    assert len(out) >= 1 or b"\xfa" in payload  # only a false sync may hide the good frame
    for m in out:
        if m.heading_deg is not None and math.isfinite(m.heading_deg):
            assert 0.0 <= m.heading_deg < 360.0


@SETTINGS
@given(
    st.sampled_from(CAPTURES),
    st.lists(st.tuples(st.integers(0, 15350), st.integers(0, 7)), min_size=1, max_size=8),
)
def test_flipped_bits_never_raise(name: str, flips: list[tuple[int, int]]) -> None:
    data = bytearray(capture(name))
    frames = scan_frames(bytes(data))
    hits: list[int] = []
    for pos, bit in {p % len(data): b for p, b in flips}.items():  # one bit per byte
        data[pos] ^= 1 << bit
        hits += [k for k, (o, _, n) in enumerate(frames) if o <= pos < o + n]
    out, dec = decode_all(bytes(data))
    assert no_internal_errors(dec)
    ref, _ = decode_all(capture(name))
    got_pcs = {m.packet_counter for m in out}
    # every untouched frame still comes out
    assert {ref[k].packet_counter for k in range(100) if k not in hits} <= got_pcs
    if len(set(hits)) == len(hits):
        # one flip in a frame always breaks its 8-bit sum (it changes it by +-2^k): the
        # frame is dropped and its bytes counted. Two flips in one frame can cancel
        # (e.g. MID 0x36 -> 0x34 and a data byte +2): the sum is a weak check.
        assert dec.stats.discarded_bytes > 0
        assert len(out) <= 100 - len(hits) + len(flips)


def test_sample_time_fine_clock_removes_read_jitter() -> None:
    """Three 100 Hz frames arriving in one UART read get their true 10 ms spacing; the
    anchor is the lowest delay seen, so a late read does not move the timeline."""
    from drivers.xsens import STF_WRAP, XsensDecoder, encode

    def frame(k: int) -> bytes:
        stf = (STF_WRAP - 150 + 100 * k) % STF_WRAP  # wraps after the second frame
        m = ImuSample(0.0, 0.0, packet_counter=k, sample_time_fine=stf, roll_deg=1.0)
        return encode(m)

    dec = XsensDecoder(clock="sample_time_fine", latency_s=0.002)
    t0 = 1_700_000_000.0
    out = dec.feed(frame(0), t0 + 0.005)  # first frame, 5 ms transport delay
    out += dec.feed(frame(1) + frame(2) + frame(3), t0 + 0.045)  # a late read of three
    out += dec.feed(frame(4), t0 + 0.041)  # fast again: 1 ms delay, the new floor
    times = [m.t_valid for m in out]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert gaps[:3] == pytest.approx([0.01] * 3, abs=2e-6)  # 100 ppm drift allowance
    assert times[-1] == pytest.approx(t0 + 0.041 - 0.002)  # re-anchored on the new floor
    assert times[0] == pytest.approx(t0 + 0.005 - 0.002)  # before the floor was lowered
    rx = XsensDecoder(clock="rx").feed(frame(1) + frame(2), t0)
    assert rx[0].t_valid == rx[1].t_valid  # what the rx clock does to the same read


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600).map(lambda b: b.replace(b"\xfa", b"\x00")),
       st.integers(min_value=0, max_value=255))
def test_checksum_verdict_at_any_length(payload: bytes, delta: int) -> None:
    """A frame passes iff its byte sum is 0 mod 256, short (Adler-32) or long (sum). (No
    preamble byte inside, so that no false frame starts in the payload after a resync.)"""
    frame = bytearray(encode_frame(0x40, payload))
    frame[-1] = (frame[-1] + delta) & 0xFF
    dec = XsensDecoder()
    dec.feed(bytes(frame), 1.0)
    assert dec.stats.frames == (1 if delta == 0 else 0)
    if delta:
        assert dec.stats.checksum_errors == 1
