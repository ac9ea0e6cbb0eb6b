"""JSON output: always valid strict JSON, NaN -> null, numpy cast, fixed schema and key
order, byte-identical for the same input."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from navd.outputs.json import (
    MAX_DATAGRAM_BYTES,
    MODES,
    SCHEMA_VERSION,
    STATUS_VERSION,
    JsonFormatter,
    dumps,
    merge_parts,
    sanitize,
    split_report,
)
from navd.solution import Solution

T0 = datetime(2024, 5, 17, 10, 30, 15, 250000, tzinfo=UTC).timestamp()

SOLUTION_KEYS = [
    "type", "version", "t_valid", "t_valid_unix", "mode", "lat_deg", "lon_deg", "depth_m",
    "height_ellipsoid_m", "geoid_sep_m", "sigma_north_m", "sigma_east_m", "sigma_down_m",
    "roll_deg", "pitch_deg", "heading_deg", "vel_north_mps", "vel_east_mps", "vel_down_mps",
    "sensors",
]


def strict_loads(b: bytes) -> dict[str, Any]:
    """Parse like a browser's JSON.parse: NaN / Infinity are errors."""
    def bad(name: str) -> None:
        raise ValueError(f"non-standard JSON constant {name}")
    assert b.endswith(b"\n") and b.count(b"\n") == 1
    obj = json.loads(b.decode("utf-8"), parse_constant=bad)
    assert isinstance(obj, dict)
    return obj


def sol(**kw: object) -> Solution:
    base: dict[str, object] = dict(
        t_valid=T0, lat_deg=43.502056667, lon_deg=-7.27572, depth_m=150.2,
        height_ellipsoid_m=-98.1, sigma_north_m=0.4, sigma_east_m=0.3, sigma_down_m=0.05,
        roll_deg=1.5, pitch_deg=-2.25, heading_deg=123.456, vel_ned_mps=(0.5, -0.25, 0.01),
        geoid_sep_m=52.1, mode="fused",
    )
    base.update(kw)
    return Solution(**base)  # type: ignore[arg-type]


def test_solution_schema_values_and_key_order() -> None:
    out = JsonFormatter().solution(sol(), sensors={"dvl": {"state": "ok", "age_s": 0.2}})
    d = strict_loads(out)
    assert list(d) == SOLUTION_KEYS
    assert d["type"] == "solution" and d["version"] == SCHEMA_VERSION == 1
    assert d["t_valid"] == "2024-05-17T10:30:15.250000Z"
    assert d["t_valid_unix"] == T0
    assert (d["lat_deg"], d["lon_deg"], d["depth_m"]) == (43.502056667, -7.27572, 150.2)
    assert (d["vel_north_mps"], d["vel_east_mps"], d["vel_down_mps"]) == (0.5, -0.25, 0.01)
    assert d["mode"] == "fused" and d["mode"] in MODES
    assert d["sensors"] == {"dvl": {"age_s": 0.2, "state": "ok"}}


def test_golden_bytes() -> None:
    """Pinned bytes: any change of schema, order or float formatting shows here."""
    out = JsonFormatter().solution(sol(vel_ned_mps=None), sensors={"imu": {"state": "ok"}})
    assert out == (
        b'{"type":"solution","version":1,"t_valid":"2024-05-17T10:30:15.250000Z",'
        b'"t_valid_unix":1715941815.25,"mode":"fused","lat_deg":43.502056667,'
        b'"lon_deg":-7.27572,"depth_m":150.2,"height_ellipsoid_m":-98.1,"geoid_sep_m":52.1,'
        b'"sigma_north_m":0.4,"sigma_east_m":0.3,"sigma_down_m":0.05,"roll_deg":1.5,'
        b'"pitch_deg":-2.25,"heading_deg":123.456,"vel_north_mps":null,"vel_east_mps":null,'
        b'"vel_down_mps":null,"sensors":{"imu":{"state":"ok"}}}\n'
    )


def test_nan_and_inf_become_null_everywhere() -> None:
    s = sol(lat_deg=math.nan, depth_m=math.inf, sigma_down_m=-math.inf,
            vel_ned_mps=(math.nan, 1.0, math.inf), mode="no_fix")
    sensors = {"dvl": {"altitude_m": math.nan, "ranges": [1.0, math.inf]}}
    d = strict_loads(JsonFormatter().solution(s, sensors=sensors))
    assert d["lat_deg"] is None and d["depth_m"] is None and d["sigma_down_m"] is None
    assert (d["vel_north_mps"], d["vel_east_mps"], d["vel_down_mps"]) == (None, 1.0, None)
    assert d["sensors"] == {"dvl": {"altitude_m": None, "ranges": [1.0, None]}}


def test_stdlib_would_emit_invalid_json_for_nan() -> None:
    """The pitfall this module exists for: NaN and infinities are not JSON."""
    assert json.dumps({"x": math.nan}) == '{"x": NaN}'
    with pytest.raises(ValueError, match=r"non\-standard JSON constant NaN"):
        strict_loads(b'{"x": NaN}\n')


def test_numpy_scalars_and_arrays_are_cast() -> None:
    s = sol(lat_deg=np.float64(10.5), lon_deg=np.float32(20.25), depth_m=np.float64("nan"),
            vel_ned_mps=(np.float32(0.5), np.float64(0.0), np.float16(1.0)))
    sensors = {
        "imu": {"count": np.int64(7), "ok": np.bool_(True), "bias": np.array([0.1, np.nan]),
                "temp": np.float32(21.5)},
    }
    d = strict_loads(JsonFormatter().solution(s, sensors=sensors))
    assert (d["lat_deg"], d["lon_deg"], d["depth_m"]) == (10.5, 20.25, None)
    assert d["vel_north_mps"] == 0.5
    assert d["sensors"] == {"imu": {"bias": [0.1, None], "count": 7, "ok": True, "temp": 21.5}}


def test_negative_zero_and_rounding_resolution() -> None:
    d = strict_loads(JsonFormatter().solution(sol(depth_m=-0.0, lat_deg=-1e-12,
                                                  heading_deg=0.123456789)))
    out = JsonFormatter().solution(sol(depth_m=-0.0, lat_deg=-1e-12))
    assert b"-0.0" not in out
    assert d["depth_m"] == 0.0 and d["lat_deg"] == 0.0
    assert d["heading_deg"] == 0.1235


def test_sensor_dict_order_does_not_change_bytes() -> None:
    f = JsonFormatter()
    a = f.solution(sol(), sensors={"dvl": {"a": 1, "b": 2}, "imu": {"state": "ok"}})
    b = f.solution(sol(), sensors={"imu": {"state": "ok"}, "dvl": {"b": 2, "a": 1}})
    assert a == b


def test_time_fields_agree_at_microsecond_rounding() -> None:
    midnight = datetime(2025, 1, 1, tzinfo=UTC).timestamp()
    d = strict_loads(JsonFormatter().solution(sol(t_valid=midnight - 0.0000004)))
    assert d["t_valid"] == "2025-01-01T00:00:00.000000Z"
    assert d["t_valid_unix"] == midnight


def test_status_datagram() -> None:
    f = JsonFormatter(source="rov1")
    (out,) = f.status(
        T0, mode="dead_reckoning",
        sensors={"usbl": {"state": "stale", "age_s": 12.0}, "dvl": {"state": "ok"}},
        counters={"dvl": {"frames": np.int64(100), "checksum_errors": 0}, "udp": {"sent": 5}},
        last_fix=None,
    )
    d = strict_loads(out)
    assert list(d) == ["type", "version", "source", "t_valid", "t_valid_unix", "part", "parts",
                       "mode", "sensors", "counters", "last_fix"]
    assert d["type"] == "status" and d["source"] == "rov1" and d["version"] == STATUS_VERSION
    assert d["part"] == 0 and d["parts"] == 1
    assert list(d["sensors"]) == ["dvl", "usbl"]
    assert d["counters"] == {"dvl": {"checksum_errors": 0, "frames": 100}, "udp": {"sent": 5}}


def big_report(n_sensors: int) -> dict[str, Any]:
    """A status report shaped like the daemon's, ``n_sensors`` sensors with long reasons."""
    sensors = {
        f"sensor{i:02d}": {
            "state": "down", "port_state": "down", "age_s": None, "rate_hz": 0.0,
            "port_reason": f"could not open port /dev/serial/by-id/usb-FTDI_{i}: [Errno 2] "
                           "No such file or directory",
            "errors": {k: i for k in ("checksum_errors", "length_errors", "parse_errors")},
            "refused": {"gate": i}, "messages": 10 * i,
        }
        for i in range(n_sensors)
    }
    counters = {"ports": {n: {"opens": 1, "losses": 0, "state": "open"} for n in sensors},
                "tracker": {"filter": {"fixes": 4, "implausible": {"Depth.depth_m": 2}}}}
    return JsonFormatter(source="rov1").status_dict(
        T0, "fused", sensors, counters, last_fix={"accepted": False, "reason": "gate"},
        diagnosis=["usbl: no fix for 31 s", "dvl: no bottom lock"])


@pytest.mark.parametrize("n_sensors", [1, 5, 12, 40])
def test_status_report_split_into_datagrams_that_fit(n_sensors: int) -> None:
    """Any report, whatever its keys (a section the formatter never heard of included),
    becomes datagrams of at most 1,400 bytes whose merge is the report, key order kept."""
    report = big_report(n_sensors)
    parts = split_report(report)
    assert all(len(p) <= MAX_DATAGRAM_BYTES for p in parts), [len(p) for p in parts]
    docs = [strict_loads(p) for p in parts]
    assert [d["part"] for d in docs] == list(range(len(parts)))
    assert {d["parts"] for d in docs} == {len(parts)}
    for d in docs:  # every part is a status datagram on its own: header and mode
        assert d["type"] == "status" and d["t_valid"] == report["t_valid"]
        assert d["mode"] == "fused" and d["source"] == "rov1"
        assert dumps(d) == parts[docs.index(d)]  # the bytes dumps() gives
    merged = merge_parts(reversed(parts))  # in any order
    assert merged == report
    assert json.dumps(merged) == json.dumps(report)  # same key order
    if len(dumps(report)) <= MAX_DATAGRAM_BYTES - 30:
        assert len(parts) == 1


def test_status_split_is_deterministic_and_tight() -> None:
    report = big_report(12)
    assert split_report(report) == split_report(json.loads(json.dumps(report)))
    parts = split_report(report)
    # packed in document order: no part could have taken the next part's first piece
    # without passing the limit, so no more parts than the bytes need (+1)
    total = sum(len(p) for p in parts)
    assert len(parts) <= total // MAX_DATAGRAM_BYTES + 2


KEYS = st.sampled_from(["a", "dvl", "imu", "state", "errors", "x" * 40, "é", "counters"])
LEAVES = st.one_of(st.none(), st.booleans(), st.integers(), st.text(max_size=400),
                   st.floats(allow_nan=False, allow_infinity=False))
TREES = st.recursive(LEAVES, lambda c: st.dictionaries(KEYS, c, max_size=6), max_leaves=40)


@settings(max_examples=100, deadline=None)
@given(body=st.dictionaries(KEYS, TREES, max_size=6), limit=st.sampled_from([512, 800, 1400]))
def test_split_property_any_report(body: dict[str, Any], limit: int) -> None:
    report = {**JsonFormatter().status_dict(T0, "coasting"), **sanitize(body)}
    parts = split_report(report, limit)
    assert all(len(p) <= limit for p in parts)
    merged = merge_parts(parts)
    # strings too long for one datagram are cut (ending in an ellipsis), nothing else
    if all(len(dumps({"x": v})) < limit - 200 for v in report.values()):
        assert merged == report


def test_split_cuts_a_leaf_too_long_for_any_datagram() -> None:
    report = JsonFormatter().status_dict(T0, None, note="x" * 5000)
    parts = split_report(report)
    assert all(len(p) <= MAX_DATAGRAM_BYTES for p in parts)
    note = merge_parts(parts)["note"]
    assert note.endswith("\u2026") and 500 < len(note) < 1400


def test_split_rejects_a_limit_too_small_for_the_header() -> None:
    with pytest.raises(ValueError, match="too small"):
        split_report(big_report(1), 100)


def test_sanitize_odd_objects() -> None:
    from navd.outputs.transports import OutputStats

    assert sanitize({1: b"\x01\xff", "s": {3, 1, 2}, "t": (1, 2)}) == {
        "1": "01ff", "s": [1, 2, 3], "t": [1, 2]}
    assert sanitize(OutputStats(sent=3))["sent"] == 3
    assert sanitize(ValueError("bad port")) == "bad port"  # falls back to str()


finite_or_not = st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True))


@settings(max_examples=200, deadline=None)
@given(
    vals=st.lists(finite_or_not, min_size=12, max_size=12),
    t=st.floats(0, 4102444800, allow_nan=False),
    mode=st.sampled_from(MODES),
    health=st.dictionaries(st.text(max_size=5), st.one_of(finite_or_not, st.text(max_size=5),
                                                          st.integers(), st.booleans())),
)
def test_any_solution_is_valid_deterministic_json(vals: list[float | None], t: float,
                                                  mode: str, health: dict[str, object]) -> None:
    s = Solution(t_valid=t, lat_deg=vals[0], lon_deg=vals[1], depth_m=vals[2],
                 height_ellipsoid_m=vals[3], sigma_north_m=vals[4], sigma_east_m=vals[5],
                 sigma_down_m=vals[6], roll_deg=vals[7], pitch_deg=vals[8],
                 heading_deg=vals[9], vel_ned_mps=(vals[10], vals[11], 0.0),  # type: ignore[arg-type]
                 geoid_sep_m=None, mode=mode)
    a = JsonFormatter().solution(s, sensors={"x": health})
    b = JsonFormatter().solution(s, sensors={"x": dict(reversed(list(health.items())))})
    assert a == b
    d = strict_loads(a)
    assert list(d) == SOLUTION_KEYS
    for k in ("lat_deg", "depth_m", "heading_deg"):
        v = d[k]
        assert v is None or (isinstance(v, float) and math.isfinite(v))


@settings(max_examples=500, deadline=None)
@given(st.floats(-62_135_596_800.0, 253_402_300_799.0) | st.floats(-1e6, 4e9))
def test_time_fields_match_datetime_strftime(t: float) -> None:
    """The time fields built from the date's ordinal are what datetime + strftime print
    (the way they were first written), to the microsecond, around midnight and in far
    years; and both raise alike where datetime runs out of years."""
    from datetime import timedelta

    from navd.outputs.json import _time_fields

    us = round(t * 1_000_000)
    try:
        dt = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=us)
        want: Any = (dt.strftime("%Y-%m-%dT%H:%M:%S.%fZ"), us / 1_000_000)
    except OverflowError:
        want = OverflowError
    try:
        got: Any = _time_fields(t)
    except OverflowError:
        got = OverflowError
    assert got == want


@settings(max_examples=300, deadline=None)
@given(
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=4),
        lambda inner: st.lists(inner, max_size=3)
        | st.dictionaries(st.text(max_size=3) | st.integers(-3, 3), inner, max_size=3),
        max_leaves=12,
    )
)
def test_sanitize_exact_types_first_is_the_same(obj: Any) -> None:
    """sanitize's short path for the exact built-in types gives what its general path
    gives (a subclass of dict takes the general one), keys sorted, NaN/inf as None."""
    class D(dict):  # type: ignore[type-arg]
        pass

    def wrap(o: Any) -> Any:  # the same structure through the general (isinstance) path
        if type(o) is dict:
            return D((k, wrap(v)) for k, v in o.items())
        if type(o) is list:
            return [wrap(v) for v in o]
        return o

    try:
        want: Any = sanitize(wrap(obj))
    except TypeError:  # keys 1 and "1" in one dict: both paths sort them alike
        want = TypeError
    try:
        got: Any = sanitize(obj)
    except TypeError:
        got = TypeError
    assert json.dumps(got) == json.dumps(want)


_maybe = st.none() | st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e3, 1e3)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(0.0, 4e9), _maybe, _maybe, _maybe, _maybe, _maybe, _maybe, _maybe,
    st.none() | st.tuples(_maybe, _maybe, _maybe), _maybe,
    st.sampled_from(["init", "fused", "dead_reckoning", "coasting", "no_fix"]),
    st.none() | st.text(max_size=6),
    st.none() | st.dictionaries(st.text(max_size=4), st.dictionaries(
        st.sampled_from(["state", "age_s"]), st.none() | st.floats() | st.text(max_size=3)),
        max_size=4),
)  # fmt: skip
def test_solution_bytes_are_dumps_of_the_dict(
    t: float, lat: Any, lon: Any, depth: Any, h: Any, sn: Any, se: Any, roll: Any,
    vel: Any, geoid: Any, mode: str, source: str | None, sensors: Any,
) -> None:  # fmt: skip
    """The solution datagram written directly is ``dumps(solution_dict(...))``: any
    numbers (None, NaN, infinities, -0.0), any source (escaped), any sensors."""
    sol = Solution(t, lat, lon, depth, h, sn, se, sn, roll, roll, roll, vel, geoid, mode)
    fmt = JsonFormatter(source=source)
    assert fmt.solution(sol, sensors) == dumps(fmt.solution_dict(sol, sensors))
    fmt.source = "other"  # the kept head follows the source
    assert fmt.solution(sol, sensors) == dumps(fmt.solution_dict(sol, sensors))


_sensor_value = (st.none() | st.floats() | st.text(max_size=3) | st.integers()
                 | st.booleans())


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.text(max_size=4) | st.integers(), st.dictionaries(
    st.sampled_from(["state", "age_s", "x"]), _sensor_value) | _sensor_value, max_size=6))
def test_sensors_text_is_the_encoder_of_sanitize(sensors: dict[Any, Any]) -> None:
    """The solution's sensors, written directly for the pipeline's usual summary, are
    the encoder's bytes of sanitize() for any mapping (other shapes go through it)."""
    from navd.outputs.json import _ENCODE, _sensors_text

    assert _sensors_text(sensors) == _ENCODE(sanitize(sensors))
