"""``navd decode``: bytes -> one JSON object per decoded message (JSON Lines), like gpsd's
``gpsdecode``.

Reads a plain byte file (``cat /dev/ttyUSB0 > dvl.bin``) with ``--driver NAME``, or a
capture directory with ``--port NAME`` (driver and options from its manifest). The last
line is a ``{"type": "stats", ...}`` object with the decoder's counters.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any

import drivers
from drivers.base import Decoder
from navd.capture import CaptureReader, read_manifest
from navd.config import check_driver_options, parse_option_values
from navd.errors import CaptureError

#: bytes per feed() when decoding a plain file (a serial read is of this order)
PLAIN_CHUNK = 4096


def _jsonable(value: Any) -> Any:
    """Message field -> JSON value: tuples to lists, NaN/inf to null, bytes to hex."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, bytes):
        return value.hex()
    if hasattr(value, "item") and callable(value.item):  # numpy scalar
        return _jsonable(value.item())
    return value


def message_to_dict(msg: Any) -> dict[str, Any]:
    """A message dataclass -> ``{"type": ClassName, field: value, ...}``, plus the
    convenience keys ``navd decode`` promises for PD0 and Xsens frames."""
    d: dict[str, Any] = {"type": type(msg).__name__}
    for f in dataclasses.fields(msg):
        d[f.name] = _jsonable(getattr(msg, f.name))
    if d["type"] == "DvlVelocity":
        d["bt_velocity_mps"] = d["reported_mps"] if d.get("kind") == "bottom" else None
    return d


def parse_options(pairs: Iterable[str]) -> dict[str, Any]:
    """``k=v`` strings -> options, values parsed as YAML scalars (``latency_s=0.2``)."""
    return parse_option_values(pairs)


def _plain_chunks(f: IO[bytes]) -> Iterator[tuple[bytes, float]]:
    while chunk := f.read(PLAIN_CHUNK):
        yield chunk, 0.0


def decode_stream(decoder: Decoder, chunks: Iterable[tuple[bytes, float]], out: IO[str]) -> int:
    """Feed chunks, write JSON Lines; returns the number of messages."""
    n = 0
    for data, t_rx in chunks:
        for msg in decoder.feed(data, t_rx):
            out.write(json.dumps(message_to_dict(msg), allow_nan=False) + "\n")
            n += 1
    stats = {"type": "stats", "driver": decoder.name, **decoder.stats.as_dict()}
    out.write(json.dumps(stats, allow_nan=False) + "\n")
    return n


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="raw byte file, or a capture directory (with --port)")
    p.add_argument("--driver", help=f"one of: {', '.join(sorted(drivers.REGISTRY))}")
    p.add_argument("--port", help="port name inside a capture directory")
    p.add_argument(
        "--option", "-o", action="append", default=[], metavar="K=V", help="driver option"
    )


def main(args: argparse.Namespace) -> int:
    path = Path(args.file)
    try:
        options = parse_options(args.option)
        if path.is_dir():
            manifest = read_manifest(path)
            if not args.port or args.port not in manifest.ports:
                names = ", ".join(manifest.ports)
                print(f"navd decode: {path}: give --port, one of: {names}", file=sys.stderr)
                return 2
            info = manifest.ports[args.port]
            driver = args.driver or info.driver
            opts = {**info.options, **options}
            check_driver_options(driver, opts)
            decoder = drivers.make_decoder(driver, **opts)
            with CaptureReader(path / info.file) as reader:
                decode_stream(decoder, ((c.data, c.t_rx) for c in reader), sys.stdout)
            return 0
        if not args.driver:
            print("navd decode: --driver is required for a plain byte file", file=sys.stderr)
            return 2
        check_driver_options(args.driver, options)
        decoder = drivers.make_decoder(args.driver, **options)
        with open(path, "rb") as f:
            decode_stream(decoder, _plain_chunks(f), sys.stdout)
        return 0
    except BrokenPipeError:  # `navd decode ... | head`: the reader is done, so are we
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - no flush error at exit
        return 0
    except (drivers.UnknownDriverError, CaptureError, ValueError, OSError) as exc:
        print(f"navd decode: {exc}", file=sys.stderr)
        return 2
