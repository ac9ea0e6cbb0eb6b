"""What a replay reads: a navd capture directory, or the logs users bring (``--port``).

:func:`open_input` gives a :class:`ReplayInput` (a manifest of the ports and their chunks in
arrival order); :func:`replay_config` the Config of the replay and where it came from:

- a capture whose manifest describes its configuration (``navd run`` and ``navd simulate``
  write it: each port's mounting and timeout, the vehicle, the filter;
  docs/capture-format.md) replays with it;
- ``-c CONFIG`` overrides it (vehicle, filter, outputs; each port's mounting, timeouts and
  latency where the config states them, e.g. ``navd calibrate --write``'s); the drivers
  and their options stay the capture's;
- an older capture, or logs, without ``-c``: defaults, and the summary says so.

Logs: ``--port NAME=DRIVER[,KEY=VALUE...]:FILE[@BAUD]`` (several allowed), placed on their
own clocks by :mod:`navd.logs` (plain bytes) or their receive-time prefixes (timestamped
text).
"""

from __future__ import annotations

import dataclasses
import heapq
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

import drivers
from navd.capture import (
    CaptureReader,
    Chunk,
    Manifest,
    PortInfo,
    dump_yaml,
    iter_merged_chunks,
    read_manifest,
)
from navd.config import (
    Config,
    FilterConfig,
    PortConfig,
    SerialSettings,
    VehicleConfig,
    load_config,
    parse_config,
)
from navd.errors import CaptureError, ConfigError
from navd.logs import PortLog, parse_log_spec, read_logs

# --------------------------------------------------------------------------- input


@dataclass
class ReplayInput:
    """What to replay: the ports (as a manifest) and how to iterate their chunks."""

    manifest: Manifest
    directory: Path | None = None  # a navd capture
    logs: dict[str, PortLog] = field(default_factory=dict)  # --port logs, placed

    def chunks(self) -> Iterator[tuple[str, bytes, float]]:
        """``(port, data, t_rx)`` in arrival order (the order the daemon read them)."""
        if self.directory is not None:
            yield from iter_merged_chunks(self.directory, quiet=True)
            return
        streams = [
            _keyed(i, name, log.chunks) for i, (name, log) in enumerate(self.logs.items())
        ]
        for _t, _i, _s, name, c in heapq.merge(*streams):
            yield name, c.data, c.t_rx

    def baud(self, port: str) -> int | None:
        b = self.manifest.ports[port].serial.get("baud")
        return int(b) if b else None

    @property
    def where(self) -> str:
        """The manifest file (a capture) or ``--port`` (logs), for messages."""
        return str(self.directory / "manifest.yaml") if self.directory else "--port"


def _keyed(idx: int, name: str, it: Sequence[Chunk]) -> Iterator[tuple[int, int, int, str, Chunk]]:
    for seq, c in enumerate(it):
        yield (c.t_rx_ns, idx, seq, name, c)


def open_input(
    capture: str | os.PathLike[str] | None,
    ports: Sequence[str] = (),
    start_utc: str | None = None,
    base_config: Config | None = None,
) -> ReplayInput:
    """A capture directory, or logs given as ``--port`` specs (not both). For logs the
    base config gives each port's latency and options (a spec's own win)."""
    if capture is not None and ports:
        raise ValueError("give a capture directory or --port files, not both")
    if capture is not None:
        d = Path(capture)
        if not d.is_dir():
            raise CaptureError(
                f"{d}: not a capture directory (for a log file use --port NAME=DRIVER:FILE)"
            )
        manifest = read_manifest(d)
        for info in manifest.ports.values():  # a missing file, a cut magic: said now
            CaptureReader(d / info.file, quiet=True).close()
        return ReplayInput(manifest=manifest, directory=d)
    if not ports:
        raise ValueError("nothing to replay: give a capture directory or --port specs")
    specs = [parse_log_spec(s) for s in ports]
    latency: dict[str, float] = {}
    options: dict[str, dict[str, Any]] = {}
    bauds: dict[str, int] = {}
    if base_config is not None:
        for spec in specs:
            bp = base_config.ports.get(spec.name)
            if bp is not None and bp.driver == spec.driver:
                latency[spec.name] = bp.latency_s
                options[spec.name] = dict(bp.options)
                bauds[spec.name] = bp.serial.baud
    logs = read_logs(specs, start_utc, latency, options, bauds)
    return ReplayInput(manifest=logs_manifest(logs), logs=logs)


def logs_manifest(logs: dict[str, PortLog]) -> Manifest:
    """The manifest of placed logs (what ``navd import`` writes): each port's driver, its
    options with ``latency_s``, the baud, the file; where the times came from in
    ``imported``."""
    from navd.capture import utc_iso

    ports = {
        name: PortInfo(
            driver=log.spec.driver,
            file=f"{name}.navcap",
            options={**log.options, "latency_s": log.latency_s},
            serial={"baud": log.baud} if log.baud else {},
        )
        for name, log in logs.items()
    }
    firsts = [log.chunks[0].t_rx for log in logs.values() if log.chunks]
    extra = {
        "imported": {
            name: {"file": str(log.spec.path), "clock": log.clock} for name, log in logs.items()
        }
    }
    return Manifest(start_utc=utc_iso(min(firsts) if firsts else 0.0), ports=ports, extra=extra)


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class ReplayConfig:
    """The Config of a replay, where it came from (one line for the summary), and the
    ports whose mounting is known (from the capture or ``-c``)."""

    config: Config
    source: str
    mounted: frozenset[str]
    notes: tuple[str, ...] = ()


def replay_config(inp: ReplayInput, config_path: str | None) -> ReplayConfig:
    """The Config of a replay (module doc): ports (driver, options, latency) from the
    input; mounting, timeouts, vehicle, filter and outputs from ``config_path`` when given,
    else from the capture's manifest when it records them; a latency ``config_path``
    states for a port (of the same driver) wins over the capture's."""
    for info in inp.manifest.ports.values():
        drivers.decoder_class(info.driver)  # an unknown driver: ValueError naming the valid
    if config_path:
        base = load_config(config_path)
        cfg = config_from_manifest(inp.manifest, base, inp.where)
        stated = _stated_port_keys(config_path)
        nav = _manifest_nav(inp.manifest, inp.where)
        # the config's own driver options for a port (e.g. unit, clock) complete the
        # manifest's: the manifest wins where both set one; a mounting or timeout the
        # config does not state is the capture's (when it records one)
        ports = {}
        for name, p in cfg.ports.items():
            bp = base.ports.get(name)
            if bp is not None and bp.driver == p.driver:
                p = dataclasses.replace(p, options={**bp.options, **p.options})
            info = inp.manifest.ports[name]
            keys = stated.get(name, set())
            if "mounting" not in keys and info.mounting is not None:
                p = dataclasses.replace(p, mounting=nav.ports[name].mounting)
            if "timeout_s" not in keys and info.timeout_s is not None:
                p = dataclasses.replace(p, timeout_s=nav.ports[name].timeout_s)
            if "latency_s" in keys and bp is not None and bp.driver == p.driver:
                p = dataclasses.replace(p, latency_s=bp.latency_s)  # e.g. a calibrated one
            ports[name] = p
        cfg = dataclasses.replace(cfg, ports=ports)
        mounted = {n for n in cfg.ports if "mounting" in stated.get(n, set())
                   or inp.manifest.ports[n].mounting is not None}
        from_capture = [n for n in cfg.ports if "mounting" not in stated.get(n, set())
                        and inp.manifest.ports[n].mounting is not None]
        source = f"-c {config_path}"
        if inp.manifest.navigation is not None:
            source += " (overriding the capture's own)"
        if from_capture:
            source += f"; mountings it does not state: the capture's ({', '.join(from_capture)})"
        return ReplayConfig(cfg, source, frozenset(mounted))
    cfg = config_from_manifest(inp.manifest, None, inp.where)
    mounted = {n for n, info in inp.manifest.ports.items() if info.mounting is not None}
    if inp.manifest.navigation is not None or mounted:
        what = "vehicle, filter, mountings" if inp.manifest.navigation else "mountings"
        source = f"the capture's ({inp.where}: {what})"
    elif inp.directory is None:
        source = "defaults (no -c): default vehicle, filter and mountings"
    else:
        source = ("defaults: the capture records no configuration (written before captures "
                  "carried it) and no -c was given")
    return ReplayConfig(cfg, source, frozenset(mounted))


def build_config(inp: ReplayInput, config_path: str | None) -> Config:
    """:func:`replay_config`'s Config."""
    return replay_config(inp, config_path).config


def _stated_port_keys(config_path: str) -> dict[str, set[str]]:
    """Per port of a config file, the keys it states (the parsed config cannot tell a
    default mounting from an explicit zero)."""
    try:
        doc = yaml.safe_load(Path(config_path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return {}
    ports = doc.get("ports") if isinstance(doc, dict) else None
    if not isinstance(ports, dict):
        return {}
    return {str(n): set(p) for n, p in ports.items() if isinstance(p, dict)}


def navigation_sections(manifest: Manifest, where: str = "manifest.yaml") -> dict[str, Any]:
    """The ``vehicle`` and ``filter`` sections of the manifest's navigation block, as a
    config file would hold them, without the keys this navd does not know (a newer
    writer's)."""
    nav = manifest.navigation or {}
    doc: dict[str, Any] = {}
    for section, cls in (("vehicle", VehicleConfig), ("filter", FilterConfig)):
        block = nav.get(section)
        if block is None:
            continue
        if not isinstance(block, dict):
            raise CaptureError(f"{where}: navigation.{section}: expected a mapping")
        known = {f.name for f in dataclasses.fields(cls)}
        doc[section] = {k: v for k, v in block.items() if k in known}
    return doc


def _manifest_nav(manifest: Manifest, where: str) -> Config:
    """The vehicle, filter and each port's mounting and timeout the manifest records, as a
    validated Config (defaults where it records nothing). Keys this navd does not know (a
    newer writer) are left out; a bad value is a CaptureError naming the key."""
    doc: dict[str, Any] = navigation_sections(manifest, where)
    ports: dict[str, Any] = {}
    for name, info in manifest.ports.items():
        p: dict[str, Any] = {"url": f"capture:{info.file}", "driver": info.driver}
        if info.mounting is not None:
            p["mounting"] = info.mounting
        if info.timeout_s is not None:
            p["timeout_s"] = info.timeout_s
        ports[name] = p
    doc["ports"] = ports
    try:
        return parse_config(dump_yaml(doc), where)
    except ConfigError as exc:
        key = exc.key if exc.key.startswith("ports.") else f"navigation.{exc.key}"
        raise CaptureError(f"{where}: {key}: {exc.problem}") from None


def config_from_manifest(
    manifest: Manifest, base: Config | None = None, where: str = "manifest.yaml"
) -> Config:
    """A Config whose ports are those of a capture (driver and options from its manifest;
    the manifest's ``latency_s`` option becomes the port latency). The rest comes from
    ``base`` (outputs, vehicle, filter, each port's mounting and timeout) when given, else
    from what the manifest records (:func:`replay_config`)."""
    nav = _manifest_nav(manifest, where)
    ports: dict[str, PortConfig] = {}
    for name, info in manifest.ports.items():
        options = dict(info.options)
        latency = float(options.pop("latency_s", 0.0))
        base_port = base.ports.get(name) if base is not None else None
        own = nav.ports[name]
        ports[name] = PortConfig(
            url=f"capture:{info.file}",
            driver=info.driver,
            options=options,
            serial=base_port.serial if base_port else SerialSettings(),
            latency_s=latency,
            timeout_s=base_port.timeout_s if base_port else own.timeout_s,
            mounting=base_port.mounting if base_port else own.mounting,
            name=name,
        )
    if base is None:
        return dataclasses.replace(nav, ports=ports, source="")
    return dataclasses.replace(base, ports=ports)


@dataclass(frozen=True)
class PortSpan:
    """One port of a replay's input: its first and last receive time (UNIX s), how many
    chunks, and for a capture file cut short (a crash while recording) what was cut."""

    first: float
    last: float
    chunks: int
    truncation: str | None = None


def port_spans(inp: ReplayInput) -> dict[str, PortSpan]:
    """Per port with data, its :class:`PortSpan` (for a capture, each port file is read
    through once: the stamps and whether its last record is cut)."""
    out: dict[str, PortSpan] = {}
    if inp.directory is None:
        for name, log in inp.logs.items():
            if log.chunks:
                out[name] = PortSpan(log.chunks[0].t_rx, log.chunks[-1].t_rx, len(log.chunks))
        return out
    for name, info in inp.manifest.ports.items():
        try:
            with CaptureReader(inp.directory / info.file, quiet=True) as r:
                first: int | None = None
                t_ns = n = 0
                for t_ns, _data in r.records():
                    if first is None:
                        first = t_ns
                    n += 1
                if first is not None:
                    out[name] = PortSpan(first / 1e9, t_ns / 1e9, n, r.truncation)
        except (OSError, CaptureError):
            continue
    return out


def cut_ports(inp: ReplayInput, spans: dict[str, PortSpan]) -> list[str]:
    """One line per capture file cut short: which port, what was cut, and how much earlier
    than the capture's last chunk its data ends (docs/replay.md: replayed up to the cut)."""
    if not spans:
        return []
    end = max(s.last for s in spans.values())
    out = []
    for name, s in spans.items():
        if s.truncation is None:
            continue
        file = inp.manifest.ports[name].file
        early = end - s.last
        when = (f"its data ends at {_iso(s.last)}, {_duration(early)} before the capture's "
                f"last chunk ({_iso(end)})" if early > 0 else "it still ends with the others")
        out.append(f"{name}: {file} is cut ({s.truncation}): {when}; replayed up to the cut")
    return out


def _iso(t: float) -> str:
    from navd.capture import utc_iso

    return utc_iso(t)[:19] + "Z"


def _duration(s: float) -> str:
    """``37 min 12 s``, ``2 h 05 min``, ``4.2 s``."""
    if s < 60:
        return f"{s:.1f} s"
    m, sec = divmod(round(s), 60)
    if m < 60:
        return f"{m} min {sec:02d} s"
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min"


def total_duration(inp: ReplayInput, spans: dict[str, PortSpan] | None = None) -> float | None:
    """Recorded duration (s) from the first to the last chunk (for a capture it reads
    each port file's first and last stamps, unless ``spans`` gives them)."""
    spans = port_spans(inp) if spans is None else spans
    if not spans:
        return None
    return max(s.last for s in spans.values()) - min(s.first for s in spans.values())
