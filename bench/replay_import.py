"""Logs users bring, replayed: how close to the capture they came from. Prints it.

    .venv/bin/python bench/replay_import.py [--capture fixtures/sim/demo] [--runs 3]

The capture (default: the bundled demo dive, 240 s, five ports) is exported to one log
file per port as a logger would have written it (``navd.logs.export_capture``):

- ``raw``: the bytes alone (no receive time at all);
- ``iso``: the text ports (NMEA, $PTSAG, depth) with an ISO 8601 receive-time prefix on
  each line, millisecond resolution, the binary ports (PD0, Xsens) raw;

then ``navd import``-ed with the capture's configuration (``-c``; ``navd.logs``: plain
bytes placed on the clocks they carry, prefixed lines on their prefixes) and the imported
capture replayed in process, without ``-c``. Printed per export: the horizontal distance of its track to the capture
replay's track (RMS, max; the capture's solutions against the import's interpolated at
the same time), the solutions of each, the per-port clock the import found, and the time
the placing took (median of ``--runs``). The issue's goal: within 0.1 m RMS.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from navd.cli import main as cli_main  # noqa: E402
from navd.logs import export_capture  # noqa: E402
from navd.replay.inprocess import replay_in_process  # noqa: E402
from navd.replay.input import build_config, open_input  # noqa: E402
from navd.solution import Solution  # noqa: E402
from navd.tracks import horizontal_errors  # noqa: E402

DEMO = ROOT / "fixtures" / "sim" / "demo"


def as_truth(solutions: list[Solution]) -> dict[str, object]:
    """A track as the truth dict :func:`navd.tracks.track_errors` compares against."""
    import numpy as np

    sols = [s for s in solutions if s.lat_deg is not None and s.lon_deg is not None]
    return {
        "t_unix": np.array([s.t_valid for s in sols]),
        "lat_deg": np.array([s.lat_deg for s in sols], dtype=float),
        "lon_deg": np.array([s.lon_deg for s in sols], dtype=float),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--capture", type=Path, default=DEMO)
    ap.add_argument("--config", default=None,
                    help="navd config for the import and both replays (default: "
                    "CAPTURE/navd.yaml when present)")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    cap: Path = args.capture
    config = args.config or (str(cap / "navd.yaml") if (cap / "navd.yaml").exists() else None)
    inp = open_input(cap)
    ref = replay_in_process(build_config(inp, config), inp.chunks(), dead_reckoning=False)
    n_ref = sum(1 for s in ref.solutions if s.lat_deg is not None)
    print(f"capture {cap} (config {config}): {ref.duration_s:.0f} s, {n_ref} solutions "
          "with a position")
    truth = as_truth(ref.solutions)
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("raw", "iso"):
            specs = export_capture(cap, Path(tmp) / kind, None if kind == "raw" else "iso")
            walls = []
            for run in range(args.runs):
                out = Path(tmp) / f"{kind}-capture-{run}"
                argv = ["import", "-q", "--out", str(out)] + [a for s in specs
                                                                  for a in ("--port", s)]
                t0 = time.perf_counter()
                rc = cli_main(argv + (["-c", config] if config else []))
                walls.append(time.perf_counter() - t0)
                if rc != 0:
                    print(f"{kind}: navd import failed ({rc})")
                    return 1
            imported = open_input(out)
            res = replay_in_process(build_config(imported, None), imported.chunks(),
                                    dead_reckoning=False)
            err = horizontal_errors(res.solutions, truth)
            n = sum(1 for s in res.solutions if s.lat_deg is not None)
            print(f"\n{kind}: {len(specs)} logs imported in {statistics.median(walls):.2f} s "
                  f"(median of {args.runs}), replayed: {n} solutions with a position")
            for name, how in imported.manifest.extra["imported"].items():
                print(f"  {name}: {how['clock']}")
            if err is None:
                print("  no overlap with the capture's track")
                worst = float("inf")
                continue
            print(f"  track vs the capture replay's: RMS {err[0]:.3f} m, max {err[1]:.3f} m "
                  f"over {err[2]} solutions")
            worst = max(worst, err[0])
    ok = worst <= 0.1
    print(f"\nworst RMS {worst:.3f} m: goal <= 0.1 m {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
