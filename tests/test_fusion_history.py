"""Rollback to time of validity: a late measurement gives the same result as an on-time one."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from navd.fusion.history import History, Measurement, Step

# a toy filter: state = (t, x, log) ; propagate integrates a velocity, apply blends a fix
State = tuple[float, float, tuple[str, ...]]


def prop(s: State, t: float, v: float | None) -> State:
    vel = 0.0 if v is None else v
    return (t, s[1] + vel * (t - s[0]), (*s[2], f"p{t:g}"))


def apply(s: State, m: Measurement) -> State:
    # extrapolate to the measurement's own time, then blend (order-sensitive, like a KF)
    pred = s[1]
    return (s[0], pred + 0.5 * (m.payload - pred), (*s[2], f"m{m.t_valid:g}"))


def run(events: list[tuple[str, float, float]], horizon: float = 100.0) -> History[State]:
    h: History[State] = History((0.0, 0.0, ()), 0.0, prop, apply, horizon_s=horizon)
    for kind, t, value in events:
        if kind == "dvl":
            h.add_step(t, value)
        else:
            h.add_measurement(t, "fix", value)
    return h


def test_late_fix_equals_on_time_fix() -> None:
    on_time = [("dvl", 1.0, 1.0), ("fix", 1.5, 3.0), ("dvl", 2.0, 1.0), ("dvl", 3.0, 1.0)]
    late = [("dvl", 1.0, 1.0), ("dvl", 2.0, 1.0), ("dvl", 3.0, 1.0), ("fix", 1.5, 3.0)]
    a, b = run(on_time), run(late)
    assert a.state == b.state
    assert b.rollbacks == 1 and a.rollbacks == 0


@settings(max_examples=200, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(2, 30))
def test_any_arrival_order_gives_the_same_state(rnd: random.Random, n: int) -> None:
    dvl = [("dvl", float(i), rnd.uniform(-2, 2)) for i in range(1, n)]
    fixes = [("fix", rnd.uniform(0.01, n - 1.01), rnd.uniform(-5, 5)) for _ in range(n // 3)]
    in_order = sorted(dvl + fixes, key=lambda e: (e[1], e[0] != "dvl"))
    shuffled_fixes = dvl + fixes  # every fix arrives after all the DVL samples
    a, b = run(in_order), run(shuffled_fixes)
    assert a.state == b.state  # bit-identical: same operations in the same order


def test_out_of_order_dvl_sample_is_inserted() -> None:
    a = run([("dvl", 1.0, 1.0), ("dvl", 2.0, 2.0), ("dvl", 3.0, 1.0)])
    b = run([("dvl", 1.0, 1.0), ("dvl", 3.0, 1.0), ("dvl", 2.0, 2.0)])
    assert abs(a.state[1] - b.state[1]) < 1e-12


def test_horizon_bounds_memory_and_refuses_old() -> None:
    finals: list[Step[State]] = []
    h: History[State] = History((0.0, 0.0, ()), 0.0, prop, apply, horizon_s=5.0)
    h.on_final = finals.append
    for i in range(1, 101):
        h.add_step(float(i), 1.0)
    assert len(h.steps) <= 7
    assert not h.add_measurement(10.0, "fix", 0.0)
    assert h.refused_too_old == 1
    h.flush()
    assert [s.t for s in finals] == [float(i) for i in range(0, 101)]


@settings(max_examples=200, deadline=None)
@given(st.randoms(use_true_random=False), st.integers(2, 30))
def test_a_fix_arriving_before_its_step_lands_in_it(rnd: random.Random, n: int) -> None:
    """A measurement valid at or after the newest step's time, arriving before the DVL
    sample of its time, is applied where it would have been had it come later."""
    dvl = [("dvl", float(i), rnd.uniform(-2, 2)) for i in range(1, n)]
    fixes = [("fix", rnd.uniform(0.01, n - 1.01), rnd.uniform(-5, 5)) for _ in range(n // 3)]
    late = dvl + fixes  # every fix after every DVL sample
    early = sorted(dvl + fixes, key=lambda e: (e[1], e[0] == "dvl"))  # fixes first on ties
    early_by_far = sorted(dvl + fixes, key=lambda e: (e[1] - (1.5 if e[0] == "fix" else 0)))
    a, b, c = run(late), run(early), run(early_by_far)
    assert a.state == b.state == c.state
