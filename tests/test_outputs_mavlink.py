"""The MAVLink output (navd/outputs/mavlink.py): pymavlink decodes every frame navd sends
(CRC, ids, field values against the solution that made them), its timing on the clock it
is given, the vision path's reset counter, the configuration and the transports (a real
UDP socket, a real TCP server that goes away)."""

from __future__ import annotations

import asyncio
import math
import socket
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav2

from navd.config import MavlinkOutputConfig, parse_config
from navd.errors import ConfigError
from navd.outputs import MavlinkFormatter, build_formatter, build_output
from navd.outputs.mavlink import GPS_LEAP_S, IGNORE_ALL, gps_week
from navd.solution import Solution

T = 1_717_243_200.25  # 2024-06-01T12:00:00.25Z


def sol(t: float = T, **kw: Any) -> Solution:
    base: dict[str, Any] = dict(
        t_valid=t, lat_deg=43.123456789, lon_deg=-6.98765432, depth_m=42.5,
        height_ellipsoid_m=-42.5, sigma_north_m=0.6, sigma_east_m=0.8, sigma_down_m=0.05,
        roll_deg=1.5, pitch_deg=-2.5, heading_deg=271.25, vel_ned_mps=(0.3, -0.4, 0.05),
        mode="fused",
    )  # fmt: skip
    base.update(kw)
    return Solution(**base)


def decode(frames: list[bytes]) -> list[Any]:
    """pymavlink's own parser over the bytes (CRC checked, no robust parsing)."""
    mav = mav2.MAVLink(None)
    out: list[Any] = []
    for f in frames:
        got = mav.parse_buffer(f) or []
        assert len(got) == 1, f
        out += got
    return out


def test_gps_input_carries_the_solution() -> None:
    fmt = MavlinkFormatter(gps_id=1, system_id=1, component_id=194)
    frames = fmt.tick(T + 0.1, sol())
    hb, origin, gi = decode(frames)
    assert [m.get_type() for m in (hb, origin, gi)] == [
        "HEARTBEAT", "SET_GPS_GLOBAL_ORIGIN", "GPS_INPUT"]  # fmt: skip
    assert (gi.get_srcSystem(), gi.get_srcComponent()) == (1, 194)
    assert hb.type == mav2.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb.autopilot == mav2.MAV_AUTOPILOT_INVALID
    s = sol()
    assert gi.time_usec == round(T * 1e6) and gi.gps_id == 1 and gi.fix_type == 3
    assert gi.lat == round(s.lat_deg * 1e7) and gi.lon == round(s.lon_deg * 1e7)  # type: ignore[operator]
    assert gi.alt == pytest.approx(-42.5)
    assert (gi.vn, gi.ve, gi.vd) == pytest.approx((0.3, -0.4, 0.05))
    assert gi.horiz_accuracy == pytest.approx(1.0)  # hypot(0.6, 0.8)
    assert gi.vert_accuracy == pytest.approx(0.05) and gi.hdop == pytest.approx(1.0)
    assert gi.yaw == 27125 and gi.satellites_visible == 10 and gi.ignore_flags == 0
    week, ms = gps_week(T)
    assert (gi.time_week, gi.time_week_ms) == (week, ms) == (2316, 6 * 86_400_000 + 43_218_250)
    assert origin.latitude == gi.lat and origin.altitude == 0


def test_speed_accuracy_is_the_filters_velocity_sigma() -> None:
    """GPS_INPUT speed_accuracy: the solution's own velocity sigma (the fusion filter's),
    the configured figure only where the tracker gives none."""
    fmt = MavlinkFormatter(speed_accuracy_mps=0.05)
    gi = decode(fmt.tick(T + 0.1, sol(sigma_speed_mps=0.0123)))[-1]
    assert gi.get_type() == "GPS_INPUT" and gi.speed_accuracy == pytest.approx(0.0123)
    gi = decode(fmt.tick(T + 0.4, sol(T + 0.3)))[-1]
    assert gi.speed_accuracy == pytest.approx(0.05)


def test_gps_week_against_a_known_date() -> None:
    """2024-06-01 is a Saturday of GPS week 2316 (2024-05-26 Sunday starts it): 6 days,
    12 h and the 18 leap seconds into the week."""
    assert GPS_LEAP_S == 18
    assert gps_week(T) == (2316, ((6 * 24 + 12) * 3600 + 18) * 1000 + 250)


def test_no_solution_is_still_sent_as_fix_type_0() -> None:
    fmt = MavlinkFormatter()
    _hb, gi = decode(fmt.tick(T, None))
    assert gi.fix_type == 0 and gi.ignore_flags == IGNORE_ALL and gi.satellites_visible == 0
    assert gi.lat == gi.lon == 0 and gi.time_usec == round(T * 1e6)
    # a stale solution, and a mode without a fix, are no fix either
    assert decode(fmt.tick(T + 0.2, sol(T - 2.5)))[0].fix_type == 0
    assert decode(fmt.tick(T + 0.4, sol(mode="init")))[0].fix_type == 0
    assert fmt.origin is None  # never set from a solution without a fix


def test_yaw_zero_is_sent_as_36000_and_none_as_0() -> None:
    fmt = MavlinkFormatter()
    assert decode([fmt.solution(sol(heading_deg=0.0))])[0].yaw == 36000
    assert decode([fmt.solution(sol(heading_deg=359.999))])[0].yaw == 36000
    assert decode([fmt.solution(sol(heading_deg=None))])[0].yaw == 0
    assert decode([MavlinkFormatter(send_yaw=False).solution(sol())])[0].yaw == 0


def test_unknown_parts_are_flagged_ignored() -> None:
    gi = decode([MavlinkFormatter().solution(sol(sigma_north_m=None, vel_ned_mps=None,
                                                 depth_m=None, height_ellipsoid_m=None))])[0]
    f = gi.ignore_flags
    assert f & mav2.GPS_INPUT_IGNORE_FLAG_HORIZONTAL_ACCURACY
    assert f & mav2.GPS_INPUT_IGNORE_FLAG_VEL_HORIZ and f & mav2.GPS_INPUT_IGNORE_FLAG_ALT
    assert not f & mav2.GPS_INPUT_IGNORE_FLAG_VERTICAL_ACCURACY


def test_heartbeat_once_a_second_and_the_origin_once() -> None:
    fmt = MavlinkFormatter(rate_hz=5.0)
    kinds: list[str] = []
    for k in range(25):  # 5 s at 5 Hz, from a whole second
        t = math.floor(T) + k / 5.0
        kinds += [m.get_type() for m in decode(fmt.tick(t, sol(t)))]
    assert kinds.count("HEARTBEAT") == 5 and kinds.count("SET_GPS_GLOBAL_ORIGIN") == 1
    assert kinds.count("GPS_INPUT") == 25
    seqs = [f[4] for f in fmt.tick(T + 10, sol(T + 10))]
    assert seqs == sorted(seqs)  # one sequence for every frame navd sends


def test_vision_position_and_the_reset_counter() -> None:
    fmt = MavlinkFormatter(position="vision_position")
    frames = fmt.tick(T, sol())
    _hb, origin, v = decode(frames)
    assert v.get_type() == "GLOBAL_VISION_POSITION_ESTIMATE"
    assert origin.get_type() == "SET_GPS_GLOBAL_ORIGIN"
    assert (v.x, v.y) == pytest.approx((0.0, 0.0), abs=1e-6) and v.z == pytest.approx(42.5)
    assert v.yaw == pytest.approx(math.radians(271.25 - 360.0), abs=1e-6)
    assert v.covariance[0] == pytest.approx(0.36) and v.covariance[6] == pytest.approx(0.64)
    assert v.reset_counter == 0
    # 1 s later, where the velocity says: no reset; 1 s more and 20 m off: a re-acquisition
    lat1 = 43.123456789 + 0.3 / 111_000.0
    [v1] = decode(fmt.tick(T + 1.0, sol(T + 1.0, lat_deg=lat1)))[1:]
    assert v1.reset_counter == 0 and v1.x == pytest.approx(0.3, abs=0.01)
    [v2] = decode(fmt.tick(T + 2.0, sol(T + 2.0, lat_deg=lat1 + 20 / 111_000.0)))[1:]
    assert v2.reset_counter == 1
    # lost, then fused again: a re-acquisition too
    assert decode(fmt.tick(T + 2.2, sol(T + 2.2, mode="no_fix"))) == []
    [v3] = decode(fmt.tick(T + 2.4, sol(T + 2.4, lat_deg=lat1 + 20 / 111_000.0)))
    assert v3.reset_counter == 2
    # the filter says it re-acquired (Solution.resets), however small the move
    [v4] = decode(fmt.tick(T + 2.6, sol(T + 2.6, lat_deg=lat1 + 20 / 111_000.0, resets=1)))
    assert v4.reset_counter == 3


def test_odometry() -> None:
    fmt = MavlinkFormatter(position="odometry")
    o = decode(fmt.tick(T, sol(heading_deg=90.0, roll_deg=0.0, pitch_deg=0.0,
                               vel_ned_mps=(0.0, 1.0, 0.0))))[-1]
    assert o.get_type() == "ODOMETRY" and o.frame_id == mav2.MAV_FRAME_LOCAL_FRD
    assert o.child_frame_id == mav2.MAV_FRAME_BODY_FRD
    # heading east, moving east: forward in the body frame
    assert (o.vx, o.vy, o.vz) == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert o.q == pytest.approx([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])


def test_formatter_from_the_config() -> None:
    cfg = parse_config("""
ports: {ap: {url: socket://127.0.0.1:5760, driver: mavlink}}
outputs:
  targets:
    - {transport: mavlink, url: "udp://127.0.0.1:14550", rate_hz: 8, gps_id: 1,
       fix_type: {coasting: 0}}
""")
    [t] = cfg.outputs.targets
    assert isinstance(t, MavlinkOutputConfig) and t.name == "mavlink-mavlink-0"
    fmt = build_formatter(t)
    assert isinstance(fmt, MavlinkFormatter) and fmt.rate_hz == 8.0
    assert fmt.fix_type(sol(mode="coasting")) == 0 and fmt.fix_type(sol()) == 3


@pytest.mark.parametrize(("target", "msg"), [
    ('{transport: mavlink, url: "udp://127.0.0.1:14550", rate_hz: 2}', "between 4 and 50"),
    ('{transport: mavlink, url: "udp://localhost"}', "expected udp://HOST:PORT"),
    ('{transport: mavlink, url: "udp://h:1", position: gps}', "must be one of gps_input"),
    ('{transport: mavlink, url: "udp://h:1", fix_type: {init: 3}}', "unknown mode 'init'"),
])  # fmt: skip
def test_bad_mavlink_targets(target: str, msg: str) -> None:
    with pytest.raises(ConfigError, match=msg) as e:
        parse_config(f"ports: {{ap: {{url: /dev/null, driver: mavlink}}}}\n"
                     f"outputs: {{targets: [{target}]}}\n", "navd.yaml")  # fmt: skip
    assert "navd.yaml:2" in str(e.value) and "outputs.targets[0]" in str(e.value)


async def test_udp_transport_delivers_frames_pymavlink_reads() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    port = rx.getsockname()[1]
    t = MavlinkOutputConfig(transport="mavlink", url=f"udp://127.0.0.1:{port}")
    out = build_output(t)
    await out.start()
    fmt = build_formatter(t)
    for data in fmt.tick(T, sol()):  # type: ignore[attr-defined]
        out.send(data)
    got = decode([rx.recv(512) for _ in range(3)])
    assert [m.get_type() for m in got] == ["HEARTBEAT", "SET_GPS_GLOBAL_ORIGIN", "GPS_INPUT"]
    assert out.stats.sent == 3
    await out.close()
    rx.close()


async def test_tcp_client_transport_reconnects_when_the_router_comes_back() -> None:
    """No server yet: frames dropped and counted; a server: delivered; it goes away and
    comes back on the same port: reconnected (counted) and delivered again."""
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    out: Any = build_output(MavlinkOutputConfig(transport="mavlink", url=f"tcp://127.0.0.1:{port}"))
    out.inner.retry_s = 0.05
    await out.start()
    frame = MavlinkFormatter().solution(sol())
    out.send(frame)
    assert out.stats.dropped == 1
    received: list[bytes] = []

    async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        received.append(await reader.readexactly(len(frame)))
        writer.close()

    async def until(cond: Any) -> None:
        for _ in range(200):
            if cond():
                return
            out.send(frame)
            await asyncio.sleep(0.02)
        raise AssertionError("timed out")

    for round_ in range(2):
        server = await asyncio.start_server(serve, "127.0.0.1", port, reuse_address=True)
        await until(lambda r=round_: len(received) > r)
        server.close()
        await server.wait_closed()
    assert received == [frame, frame] and out.stats.reopens >= 1
    await out.close()
