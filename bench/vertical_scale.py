"""Should the depth gauge teach the DVL's scale factor through its vertical velocity?

A sound-speed error scales every axis of a DVL's velocity alike, so during a descent the
depth gauge measures the scale well: on the simulator's perfectly aligned DVL that is
worth 10-20 % of the survey's RMS. A real DVL is never aligned perfectly: a residual
misalignment of a fraction of a degree puts that fraction of the forward speed into its
vertical, which is then taken for a scale error. Both, side by side, on the same draws of
``survey-1000m`` (the filter told the simulator's true noise, as ``bench/accuracy.py``):

- **off** (the default: ``dvl_vertical_scale: false``, ``dvl_vertical_sigma_mps: 0.02``)
- **on** (``dvl_vertical_scale: true``, the vertical noise kept)
- **on, no vertical noise** (``dvl_vertical_sigma_mps: 0``: navd before issue 19)

each with the DVL aligned as configured and with a residual misalignment the config is not
told (roll 0.3, pitch 0.5 deg: the simulator's ``dvl.misalignment_rpy_deg``). Printed: the
filter's and the smoother's horizontal RMS error after the first 10 minutes, over the draws.

    .venv/bin/python bench/vertical_scale.py [--draws 3] [--misalignment 0.3,0.5,0]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import accuracy as A  # noqa: E402
from navd.fusion.filter import FusionTracker  # noqa: E402
from navd.simulate import scenario as sim  # noqa: E402

SCENARIO = ROOT / "config" / "scenarios" / "survey-1000m.yaml"
VARIANTS: dict[str, dict[str, Any]] = {
    "off (default)": {},
    "on": {"dvl_vertical_scale": True},
    "on, no vertical noise": {"dvl_vertical_scale": True, "dvl_vertical_sigma_mps": 0.0},
}
SETTLE_S = 600.0


def rms_after(su: A.Setup, sols: list[Any]) -> float:
    t = np.array([s.t_valid for s in sols])
    e = su.truth.errors_ne(sols)
    late = t > t[0] + SETTLE_S
    return float(np.mean(e[late, 0] ** 2 + e[late, 1] ** 2))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--misalignment", default="0.3,0.5,0",
                    help="roll,pitch,yaw deg of the DVL the config is not told")
    args = ap.parse_args()
    mis = [float(x) for x in args.misalignment.split(",")]
    print(f"survey-1000m, {args.draws} draws, horizontal RMS (m) after {SETTLE_S / 60:.0f} "
          "min: filter / smoother")
    with tempfile.TemporaryDirectory() as tmp:
        for label, rpy in (("aligned", [0.0, 0.0, 0.0]), (f"misaligned {mis} deg", mis)):
            scn = sim.load_scenario(SCENARIO)
            scn.sensors["dvl"].misalignment_rpy_deg = rpy
            su = A.setup(scn.name, scn, Path(tmp) / label.split()[0])
            draws = list(A.draws_of(su, args.draws))
            for name, changes in VARIANTS.items():
                f = dataclasses.replace(su.fcfg, record_for_smoother=True, **changes)
                fe, se = [], []
                for _d, msgs, _rows in draws:
                    ft = FusionTracker(su.tcfg, f)
                    sols = su.truth.keep(A.run_tracker(ft, msgs))
                    sm = su.truth.keep([s for s in ft.smoothed() if s.lat_deg is not None])
                    fe.append(rms_after(su, sols))
                    se.append(rms_after(su, sm))
                print(f"{label:28} {name:24} filter {math.sqrt(np.mean(fe)):6.3f}  "
                      f"smoother {math.sqrt(np.mean(se)):6.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
