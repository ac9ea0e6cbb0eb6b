"""Why there is no solution, in a few short lines with their figures.

A pure function of what the loop already counts: each port's health (state, age, bytes,
frames, the newest sensor-clock skew: :class:`navd.health.SensorHealth`), the tracker's
counters (messages refused as implausible, USBL fixes refused for their clock, fixes of
other beacons, a fix waiting for a depth) and the solutions so far::

    dvl: 280 velocities refused: sensor clock 80,288,357 s behind the host
    no position: waiting for the first USBL fix
    usbl: 14 fixes refused (clock): fix times 3.2 s ahead of their arrival

:func:`snapshot` takes those from a :class:`~navd.pipeline.Pipeline`; :func:`diagnose`
turns a :class:`Snapshot` into at most :data:`MAX_REASONS` reasons. The daemon's status
loop logs them when solutions stop or never start (:class:`ReasonLog`: within 10 s, then
at most once a minute unless they change) and puts them in the status datagram
(``counters.diagnosis``, docs/json-output.md); ``navd replay`` prints them in its summary
and exits non-zero when it produced no solution at all.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import drivers

MAX_REASONS = 4
#: message type -> (the kind of sensor that sends it, what it is called in a reason); a
#: port's refusals are told by the first of its types here that has some
MESSAGE_KINDS: dict[str, tuple[str, str]] = {
    "DvlEnsemble": ("dvl", "ensembles"),
    "DvlVelocity": ("dvl", "velocities"),
    "ImuSample": ("imu", "samples"),
    "Depth": ("depth", "depths"),
    "UsblFix": ("usbl", "fixes"),
    "UsblRelative": ("usbl", "relative fixes"),
    "GnssFix": ("gnss", "fixes"),
}
#: sensor kinds that move the position between fixes
MOTION_KINDS = ("dvl", "imu")


@dataclass(frozen=True)
class PortView:
    """One port, as the diagnosis sees it."""

    name: str
    driver: str
    kind: str
    state: str  # ok / stale / down
    reason: str | None  # why the port is down
    age_s: float | None  # since its last message (None: none yet)
    since_state_s: float | None  # since the port opened or went down
    bytes: int
    frames: int
    messages: int
    clock_skew_s: float | None


@dataclass(frozen=True)
class Snapshot:
    """Everything :func:`diagnose` looks at."""

    ports: tuple[PortView, ...]
    solutions: int
    last_solution_age_s: float | None  # now - the last solution's t_valid
    #: the last solution has a position (a tracker not yet started emits empty ones)
    has_position: bool
    solution_timeout_s: float
    tracker: Mapping[str, Any]
    max_time_skew_s: float = 600.0
    max_fix_lead_s: float = 1.0
    beacon_id: int | None = None
    #: a running daemon (True) or the end of a replay, where ports that finished earlier
    #: than others are not "silent" and the end of the data is no "stop"
    live: bool = True

    @property
    def navigating(self) -> bool:
        """A solution with a position, no older than the timeout."""
        age = self.last_solution_age_s
        return self.has_position and age is not None and age <= self.solution_timeout_s


def snapshot(pipeline: Any, now: float, live: bool = True,
             tracker_counters: dict[str, Any] | None = None) -> Snapshot:
    """The :class:`Snapshot` of a running (or, ``live`` False, finished)
    :class:`~navd.pipeline.Pipeline` at ``now`` (its health, decoder stats and tracker
    counters: ``tracker_counters`` when the caller has them already)."""
    views = []
    for name, port in pipeline.ports.items():
        h = pipeline.health[name]
        since = None if h.t_state is None else max(0.0, now - h.t_state)
        views.append(PortView(
            name=name,
            driver=port.driver,
            kind=drivers.sensor_kind(port.driver, port.options),
            state=h.state(now),
            reason=h.port_reason,
            age_s=h.age_s(now),
            since_state_s=since,
            bytes=h.bytes_in,
            frames=int(h.stats.frames) if h.stats is not None else 0,
            messages=h.messages,
            clock_skew_s=h.clock_skew_s,
        ))
    last = pipeline.last_solution
    f = pipeline.config.filter
    return Snapshot(
        ports=tuple(views),
        solutions=pipeline.solutions,
        last_solution_age_s=None if last is None else now - last.t_valid,
        has_position=last is not None and last.lat_deg is not None,
        solution_timeout_s=pipeline.solution_timeout_s,
        tracker=(pipeline.tracker.counters() if tracker_counters is None
                 else tracker_counters),
        max_time_skew_s=f.max_time_skew_s,
        max_fix_lead_s=f.max_fix_lead_s,
        beacon_id=pipeline.config.vehicle.usbl_beacon_id,
        live=live,
    )


def _seconds(x: float) -> str:
    x = abs(x)
    return f"{x:,.0f}" if x >= 100 else f"{x:.1f}"


def _skew(skew: float) -> str:
    return f"{_seconds(skew)} s {'ahead of' if skew > 0 else 'behind'} the host"


def _counters(tracker: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the fusion filter's counters, the tracker's) from ``Tracker.counters()``."""
    filt = tracker.get("filter")
    trk = tracker.get("tracker")
    return (filt if isinstance(filt, dict) else {}), (trk if isinstance(trk, dict) else {})


def diagnose(s: Snapshot) -> list[str]:
    """At most :data:`MAX_REASONS` short reasons, the most telling first (module doc).
    Empty when nothing is wrong."""
    out: list[str] = []
    filt, trk = _counters(s.tracker)
    by_kind: dict[str, list[PortView]] = {}
    for p in s.ports:
        by_kind.setdefault(p.kind, []).append(p)

    # 1. sensor clocks far from the host's: one offset shared by them is an old recording
    #    played live; and per port, the count refused with the figure
    off = [p for p in s.ports if p.kind != "gnss" and p.clock_skew_s is not None
           and abs(p.clock_skew_s) > s.max_time_skew_s]
    explained: set[str] = set()
    if len(off) >= 2:
        skews = sorted(p.clock_skew_s for p in off if p.clock_skew_s is not None)
        if skews[-1] - skews[0] <= max(5.0, 1e-6 * max(abs(x) for x in skews)):
            out.append(
                f"{', '.join(p.name for p in off)}: one clock offset, "
                f"{_skew(skews[len(skews) // 2])} (an old recording played live?): run "
                "navd with the player's clock, --replay-clock FILE (navd replay --pty-only "
                "prints the command)"
            )
    implausible = filt.get("implausible")
    refused: dict[str, Any] = implausible if isinstance(implausible, dict) else {}
    counted: dict[str, tuple[int, str]] = {}  # port -> (count, noun), by MESSAGE_KINDS order
    for mtype, (kind, noun) in MESSAGE_KINDS.items():
        n = int(refused.get(f"{mtype}.time") or 0)
        cands = by_kind.get(kind, [])
        if not n or not cands:
            continue
        port = max(cands, key=lambda p: abs(p.clock_skew_s or 0.0))
        counted.setdefault(port.name, (n, noun))
    for p in s.ports:
        if p.name not in counted:
            continue
        n, noun = counted[p.name]
        fig = (f": sensor clock {_skew(p.clock_skew_s)}" if p.clock_skew_s is not None
               else " (clock)")
        out.append(f"{p.name}: {n:,} {noun} refused{fig}")
        explained.add(p.name)
    fixes_clock = int(filt.get("fixes_clock") or 0)
    usbl_ports = by_kind.get("usbl", [])
    if fixes_clock:
        u = usbl_ports[0] if usbl_ports else None
        fig = ""
        if u is not None and u.clock_skew_s is not None:
            sk = u.clock_skew_s
            fig = (f": fix times {_seconds(sk)} s ahead of their arrival" if sk > 0
                   else f": fixes {_seconds(sk)} s old on arrival")
        out.append(f"{u.name if u else 'usbl'}: {fixes_clock:,} fixes refused (clock){fig}")

    # 2. no position yet: what the start is waiting for
    if not s.has_position:
        why = _no_position(s, usbl_ports, filt, trk, fixes_clock)
        if why:
            out.append(why)
            explained |= {p.name for p in usbl_ports}
    elif not s.navigating and s.live:
        # 3. solutions stopped: the motion sensors
        age = s.last_solution_age_s or 0.0
        motion = [p for k in MOTION_KINDS for p in by_kind.get(k, [])]
        quiet = [p for p in motion if p.state != "ok" and p.name not in explained]
        if quiet:
            out.append(f"no solution for {_seconds(age)} s: "
                       + ", ".join(_state(p) for p in quiet))
            explained |= {p.name for p in quiet}
        elif not explained:
            out.append(f"no solution for {_seconds(age)} s")

    # 4. a port that talks but decodes nothing, and (not navigating) silent ports
    for p in s.ports:
        if p.bytes >= 1024 and p.frames == 0 and p.name not in explained:
            out.append(f"{p.name}: {p.bytes:,} bytes, no frame decoded "
                       f"(driver {p.driver}: wrong driver or baud?)")
            explained.add(p.name)
        elif p.frames >= 10 and p.messages == 0 and p.name not in explained:
            # e.g. an autopilot streaming only HEARTBEATs (docs/ardusub.md: its stream rates)
            out.append(f"{p.name}: {p.frames:,} frames, none with a measurement navd uses "
                       f"(driver {p.driver}: the decoder's reasons say what came)")
            explained.add(p.name)
    if not s.navigating and s.live:
        for p in s.ports:
            if p.state != "ok" and p.name not in explained and p.kind != "gnss":
                out.append(_state(p))
                explained.add(p.name)
    return out[:MAX_REASONS]


def _state(p: PortView) -> str:
    if p.state == "down":
        return f"{p.name} down" + (f" ({p.reason})" if p.reason else "")
    age = p.age_s if p.age_s is not None else p.since_state_s
    return f"{p.name} silent" + (f" for {_seconds(age)} s" if age is not None else "")


def _no_position(s: Snapshot, usbl: Sequence[PortView], filt: Mapping[str, Any],
                 trk: Mapping[str, Any], fixes_clock: int) -> str | None:
    unused = _all_unused(s.tracker)
    if unused is not None:
        return unused
    if not usbl:
        if _sources(s.tracker):  # the vehicle's GNSS (or any fix) is received: waiting
            return "no position: waiting for the first absolute fix"
        return ("no position: no absolute fix (no USBL port, no fix of the vehicle's own "
                "GNSS: an NMEA port or a DVL stream with antenna: vehicle)")
    p = usbl[0]
    if p.state == "down":
        return f"no position: waiting for the first USBL fix ({_state(p)})"
    if p.messages == 0:
        if p.bytes >= 64 and p.frames == 0:
            return (f"no position: {p.name}: {p.bytes:,} bytes, no fix decoded "
                    f"(driver {p.driver}: wrong driver or baud?)")
        return f"no position: waiting for the first USBL fix ({_state(p)})" if (
            p.state != "ok") else "no position: waiting for the first USBL fix"
    if fixes_clock and not filt.get("fixes"):
        return None  # the clock reason says it
    targets = filt.get("targets")
    if isinstance(targets, dict) and targets and not filt.get("fixes"):
        seen = ", ".join(f"{k} (x{v})" for k, v in sorted(targets.items()))
        return (f"no position: USBL fixes only of beacon {seen}; this vehicle is beacon "
                f"{s.beacon_id} (vehicle.usbl_beacon_id)")
    if int(trk.get("init_waiting_depth") or 0):
        return (f"no position: {int(trk['init_waiting_depth']):,} USBL fixes without a depth "
                "(no depth reading near the fix, none in the fix)")
    if int(trk.get("usbl_rejected") or 0):
        return (f"no position: {int(trk['usbl_rejected']):,} USBL fixes rejected "
                "(too few hydrophones)")
    return "no position: waiting for the first USBL fix"


# --------------------------------------------------------------------------- the fixes

#: what each absolute source is called in a line
SOURCE_NAMES = {"usbl": "USBL fixes", "gnss": "vehicle GNSS fixes"}
#: the likely cause of each reason a fix went unused (FusionStats.sources)
UNUSED_CAUSES = {
    "gate": "outside the gate: the filter and the fixes disagree (an offset, a heading, "
            "declination or mounting error, or outliers)",
    "submerged": "a depth gauge says the vehicle is deeper than filter.gnss_max_depth_m "
                 "(its zero, or the antenna's lever arm?)",
    "too_old": "older than filter.history_s when they arrived (a fix delay longer than the "
               "history?)",
    "clock": "their own time and navd's clock disagree (a sensor clock, the host clock)",
    "unconfirmed": "no later fix agreed with them before the start",
    "no_ship": "relative fixes with no ship position or heading yet (its GNSS, HDT port)",
    "no_sigma": "neither an HDOP nor a GST to weigh them",
}
#: a source whose fixes go unused more than this is said in one line
UNUSED_WARN_FRACTION = 0.2


def _sources(tracker: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    filt, _trk = _counters(tracker)
    src = filt.get("sources")
    return {k: v for k, v in src.items() if isinstance(v, Mapping)} if isinstance(
        src, Mapping) else {}


def _all_unused(tracker: Mapping[str, Any]) -> str | None:
    """``no absolute fix used: 611 vehicle GNSS fixes, all ignored (submerged 611)`` when
    fixes came and none started the filter."""
    parts = []
    for key, c in _sources(tracker).items():
        received = int(c.get("received", 0))
        if c.get("accepted"):
            return None  # started: something else is missing
        if not received:
            continue
        rejected = c.get("rejected") or {}
        why = ", ".join(f"{k} {int(v):,}" for k, v in sorted(rejected.items(),
                                                              key=lambda kv: -int(kv[1])))
        parts.append(f"{received:,} {SOURCE_NAMES.get(key, key)}, none used"
                     + (f" ({why})" if why else " (waiting for a second to confirm)"))
    return "no position: no absolute fix used: " + "; ".join(parts) if parts else None


def fix_lines(tracker: Mapping[str, Any]) -> list[str]:
    """Per absolute source, every fix accounted for: ``USBL fixes: 56 received, 54
    accepted (1 re-acquired), 2 rejected (gate 2)``; empty when the tracker keeps no such
    account (the paper's dead reckoning)."""
    out = []
    for key, c in _sources(tracker).items():
        rejected = c.get("rejected") or {}
        n_rej = sum(int(v) for v in rejected.values())
        acc = f"{int(c.get('accepted', 0)):,} accepted"
        if c.get("reacquired"):
            acc += f" ({int(c['reacquired']):,} re-acquired)"
        line = f"{SOURCE_NAMES.get(key, key)}: {int(c.get('received', 0)):,} received, {acc}"
        if c.get("not_fused"):
            line += f", {int(c['not_fused']):,} not fused (absolute_fixes: start_only)"
        line += f", {n_rej:,} rejected"
        if rejected:
            line += " (" + ", ".join(f"{k} {int(v):,}" for k, v in sorted(
                rejected.items(), key=lambda kv: -int(kv[1]))) + ")"
        out.append(line)
    return out


def fix_warnings(tracker: Mapping[str, Any],
                 fraction: float = UNUSED_WARN_FRACTION) -> list[str]:
    """One line per absolute source more than ``fraction`` of whose fixes went unused,
    with the main reason's likely cause (fixes logged but not fused on request,
    ``absolute_fixes: start_only``, are not unused)."""
    out = []
    for key, c in _sources(tracker).items():
        received = int(c.get("received", 0))
        rejected = c.get("rejected") or {}
        unused = sum(int(v) for v in rejected.values())
        if not received or unused <= fraction * received:
            continue
        reason, n = max(rejected.items(), key=lambda kv: int(kv[1]))
        out.append(
            f"{SOURCE_NAMES.get(key, key)}: {unused:,} of {received:,} unused "
            f"({100 * unused / received:.0f} %), most {reason} ({int(n):,}): "
            f"{UNUSED_CAUSES.get(reason, reason)}"
        )
    return out


# --------------------------------------------------------------------------- the sensors

#: a gauge's reading over the true depth when its unit is set wrong: (ratio, what it is)
UNIT_MISTAKES = (
    (1.0 / 0.689476, "a psi gauge read as dbar"),
    (0.689476, "a dbar gauge read as psi"),
    (0.1, "a bar gauge read as dbar, or dbar as kPa"),
    (10.0, "a dbar gauge read as bar, or kPa as dbar"),
    (1.0 / 0.3048, "feet read as metres"),
    (0.3048, "metres read as feet"),
)
ATMOSPHERE_M = 10.08  # one standard atmosphere as seawater depth (m)


def _depth_line(other: str, c: Mapping[str, Any]) -> str | None:
    n, mean, sd = int(c.get("n", 0)), float(c.get("mean_m", 0.0)), float(c.get("sd_m", 0.0))
    depth, ratio = float(c.get("depth_m", 0.0)), float(c.get("ratio", 1.0))
    sigma_other = max(0.01 * depth, 1.0) if other == "usbl" else max(0.005 * depth, 0.5)
    if n < 5 or abs(mean) <= 3.0 * math.sqrt(sigma_other**2 + sd * sd / n):
        return None
    what = "the USBL's depth of its fixes" if other == "usbl" else "the DVL's own pressure"
    cause = next((why for k, why in UNIT_MISTAKES if abs(ratio / k - 1.0) < 0.03), None)
    if cause is None and abs(mean - ATMOSPHERE_M) < 1.5:
        cause = "the atmosphere not subtracted (the depth port's atmospheric_dbar)"
    if cause is None:
        cause = "the gauge's unit, zero or lever arm?"
    side = "below" if mean > 0 else "above"
    return (f"depth: the gauge reads {abs(mean):,.1f} m {side} {what} (x{ratio:.3f}, "
            f"{n:,} compared): {cause}")


def sanity_lines(tracker: Mapping[str, Any]) -> list[str]:
    """Data contradicting the configuration, one line each with the likely cause (issue
    19 item 8): a depth gauge against the USBL's depth or the DVL's own pressure; a heading
    offset the fixes keep pulling on; a DVL scale off against the fixes."""
    san = tracker.get("sanity")
    if not isinstance(san, Mapping):
        return []
    out = []
    for other in ("usbl", "dvl"):
        c = san.get(f"depth_vs_{other}")
        line = _depth_line(other, c) if isinstance(c, Mapping) else None
        if line:
            out.append(line)
    fixes = int(san.get("fixes") or 0)
    b, sb = san.get("heading_bias_deg"), san.get("heading_bias_sigma_deg")
    if fixes >= 10 and b is not None and sb is not None and abs(b) > max(3.0 * sb, 2.0):
        decl = san.get("declination_deg")
        why = ("declination or mounting?" if decl is None else
               f"the compass's deviation or its mounting (declination {decl:+.1f} applied)?")
        # the bias is the heading's error: the heading is off by -b against the fixes
        out.append(f"heading off by {-b:+.1f} +- {sb:.1f} deg against the fixes (the "
                   f"correction to add): {why}")
    k, sk = san.get("scale"), san.get("scale_sigma")
    if fixes >= 10 and k is not None and sk is not None and abs(k - 1.0) > max(3 * sk, 0.01):
        side = "low" if k > 1.0 else "high"
        out.append(f"DVL speed {100 * abs(k - 1.0):.1f} +- {100 * sk:.1f} % {side} against "
                   "the fixes: its sound speed (EC), a scale set wrong, or the bottom moving "
                   "under it (a river's bed)?")
    return out


def warnings(tracker: Mapping[str, Any]) -> list[str]:
    """Everything said once while navigating: the fixes a source does not use
    (:func:`fix_warnings`) and data that contradicts the configuration
    (:func:`sanity_lines`)."""
    return fix_warnings(tracker) + sanity_lines(tracker)


# --------------------------------------------------------------------------- the log


#: what does not make a reason new: its figures and its parenthesised details
_DETAILS = re.compile(r"\s*\([^)]*\)")
_FIGURES = re.compile(r"[-+]?[\d,.]+")


def shape_of(line: str) -> str:
    """A reason or a warning without its figures and details: whether it is news."""
    return _FIGURES.sub("#", _DETAILS.sub("", line))


class ReasonLog:
    """When the daemon logs the reasons (pure: the caller passes the time). A bad spell
    (no solution, or none yet) is logged once it lasted ``grace_s``, again every
    ``repeat_s`` while it lasts or when the reasons change (figures and parenthesised
    details aside), and its end
    once. :meth:`update` returns ``("no_solution", reasons)``, ``("solutions_resumed",
    [])`` or None."""

    def __init__(self, grace_s: float = 4.0, repeat_s: float = 60.0) -> None:
        self.grace_s = grace_s
        self.repeat_s = repeat_s
        self._bad_since: float | None = None
        self._logged_at: float | None = None
        self._shape: tuple[str, ...] = ()

    def update(self, now: float, navigating: bool,
               reasons: Sequence[str]) -> tuple[str, list[str]] | None:
        if navigating:
            self._bad_since = None
            if self._logged_at is not None:
                self._logged_at = None
                self._shape = ()
                return "solutions_resumed", []
            return None
        if self._bad_since is None:
            self._bad_since = now
        if now - self._bad_since < self.grace_s:
            return None
        shape = tuple(shape_of(r) for r in reasons)
        due = (self._logged_at is None or now - self._logged_at >= self.repeat_s
               or shape != self._shape)
        if not due:
            return None
        self._logged_at = now
        self._shape = shape
        return "no_solution", list(reasons) or ["no solution (no reason found)"]
