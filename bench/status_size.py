"""Status datagram sizes (docs/json-output.md): the bundled demo dive (5 sensors) replayed
through ptys into a real daemon (``navd replay --pty``), every JSON datagram received;
prints the largest datagram of each type, the parts per report, and the size the whole
report would have as one datagram (what schema version 1 sent).

    .venv/bin/python bench/status_size.py [--seconds 20] [--speed 8]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from navd.outputs.json import MAX_DATAGRAM_BYTES, dumps, status_reports  # noqa: E402
from navd.receivers import UdpReceiver  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--speed", type=float, default=8.0)
    args = ap.parse_args()
    recv = UdpReceiver()
    proc = subprocess.Popen(
        [sys.executable, "-m", "navd", "replay", str(ROOT / "fixtures" / "sim" / "demo"),
         "--pty", "--speed", str(args.speed), "--udp-json", f"127.0.0.1:{recv.port}", "-q"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    got: list[tuple[float, bytes]] = []
    try:
        end = time.monotonic() + args.seconds
        while time.monotonic() < end and proc.poll() is None:
            got += recv.poll()
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGINT)  # replay's own cleanup stops its daemon
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
        recv.close()
    docs = [(t, json.loads(d)) for t, d in got]
    sizes: dict[str, list[int]] = {}
    for (_t, d), (_t2, raw) in zip(docs, got, strict=True):
        sizes.setdefault(d["type"], []).append(len(raw))
    reports = status_reports(docs)
    parts = [d["parts"] for _t, d in docs if d["type"] == "status" and d.get("part") == 0]
    whole = [len(dumps(r)) for _t, r in reports]
    for kind, s in sorted(sizes.items()):
        print(f"{kind:<9} datagrams {len(s):>5}  max {max(s):>5} B  min {min(s):>5} B")
    if reports:
        sensors = len(reports[-1][1]["sensors"])
        print(f"status reports {len(reports)} ({sensors} sensors), parts per report "
              f"{min(parts)}-{max(parts)}, the whole report as one datagram "
              f"{min(whole)}-{max(whole)} B")
    worst = max(max(s) for s in sizes.values()) if sizes else 0
    print(f"largest datagram {worst} B (limit {MAX_DATAGRAM_BYTES}): "
          + ("ok" if worst <= MAX_DATAGRAM_BYTES else "OVER"))
    return 0 if worst <= MAX_DATAGRAM_BYTES else 1


if __name__ == "__main__":
    sys.exit(main())
