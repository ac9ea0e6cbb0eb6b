"""Feeding a stream to a fresh decoder in chunks, for the chunking-invariance tests."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

from drivers.base import Decoder
from drivers.messages import Message


def feed_chunks(
    new: Callable[[], Decoder], data: bytes, cuts: list[int], t0: float, step_s: float = 1.0
) -> tuple[list[Message], dict[str, Any]]:
    """Feed ``data`` cut at ``cuts`` (taken mod len + 1, sorted) to ``new()``, chunk ``i``
    at ``t0 + i * step_s`` (``step_s`` 0: one receive time, for protocols whose lines
    without a time of their own take it), then an empty feed; the messages and the
    decoder's stats."""
    d = new()
    out: list[Message] = []
    bounds = [0, *sorted(c % (len(data) + 1) for c in cuts), len(data)]
    for i, (a, b) in enumerate(itertools.pairwise(bounds)):
        out += d.feed(data[a:b], t0 + i * step_s)
    out += d.feed(b"", t0 + 999 * step_s)
    return out, d.stats.as_dict()
