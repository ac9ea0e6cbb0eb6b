"""Decoder throughput: frames/s and MB/s for every registered driver, and PD0 against dolfyn.

Run from the repo root::

    .venv/bin/python bench/bench_drivers.py            # all drivers + the dolfyn comparison
    .venv/bin/python bench/bench_drivers.py --no-dolfyn --runs 7

Method: each fixture's bytes (repeated up to >= 256 kB so that small text fixtures time
meaningfully) are fed to a fresh decoder in 4096-byte chunks, as serial reads would come;
the figure is the median of ``--runs`` (>= 5) repetitions. ``frames`` is the decoder's own
``stats.frames``. A driver whose module does not import (yet) or has no fixture is listed
as skipped with the reason.

PD0 is also timed on a synthetic capture made with ``drivers.rdi_pd0.encode_ensemble``
(20-cell water profile + bottom track per ensemble), and dolfyn (the reference reader,
run in its own venv ``/tmp/dolfyn-venv`` through a subprocess; created if missing) reads
the same files. Goals (issue 23): PD0 >= 20x dolfyn in the same run; every other
decoder >= 100,000 frames/s. ``frames/s`` is wall time, ``CPU frames/s`` process time
(on a machine shared with other jobs the CPU figure is the one to read; a side-by-side
comparison of two checkouts is ``--ab``-style interleaving, see docs/performance.md).
"""

from __future__ import annotations

import argparse
import glob
import importlib
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# this script is itself named drivers.py: import the package explicitly from the repo root
_registry: Any = importlib.import_module("drivers")
UPSTREAM: Path = importlib.import_module("tests.upstream").UPSTREAM

#: (registry name, globs relative to the repo or, as ``upstream:...``, to the third-party
#: captures in ../shared/upstream-data, decoder options)
TABLE: list[tuple[str, list[str], dict[str, Any]]] = [
    ("rdi_pd0", ["upstream:pd0/*.000"], {}),
    ("rdi_pd6", ["fixtures/pd6/*.txt"], {}),
    ("xsens_mtdata2", ["upstream:xbus/*/output.bin"], {}),
    ("paroscientific", ["fixtures/depth/*paro*"], {}),
    ("valeport", ["fixtures/depth/*valeport*"], {}),
    ("nmea", ["upstream:nmea/*.log"], {}),
    ("posidonia", ["fixtures/posidonia/*.txt", "upstream:vendors/ixblue-gaps.log"], {}),
    ("nortek", ["fixtures/nortek/*.bin", "upstream:vendors/whoi-nortek-dvl1000-*.bin"], {}),
    ("nortek_nmea", ["fixtures/nortek/*.txt"], {}),
    ("waterlinked", ["fixtures/waterlinked/*.txt"], {}),
    ("waterlinked_json", ["fixtures/waterlinked/*.jsonl"], {}),
    ("kongsberg", ["upstream:vendors/kongsberg-hipap.log", "fixtures/kongsberg/*.txt"],
     {"utm_zone": 31, "require_checksum": False}),
    ("sonardyne", ["upstream:vendors/sonardyne-ranger2.log", "fixtures/sonardyne/*.txt"],
     {"utm_zone": 31}),
    ("phins", ["upstream:vendors/ixblue-phins-standard.log", "fixtures/phins/*.txt"], {}),
    ("mavlink", ["fixtures/mavlink/*.bin"], {}),
]
_NOT_DATA = (".md", ".py", ".json", ".chk", ".yaml", ".yml", ".pyc")  # .jsonl is data
CHUNK = 4096
MIN_BYTES = 256 * 1024
#: issue 23's goals: every decoder but PD0 (frames/s), PD0 against dolfyn (ratio)
GOAL_FPS = 100_000
GOAL_PD0_RATIO = 20.0
DOLFYN_VENV = Path("/tmp/dolfyn-venv")
DOLFYN_PIP = ["dolfyn", "numpy<2", "pandas<2.2", "xarray<2024.7", "scipy<1.14"]


def fixture_files(globs: list[str]) -> list[Path]:
    files: list[Path] = []
    for g in globs:
        base = ROOT
        if g.startswith("upstream:"):
            base, g = UPSTREAM, g.removeprefix("upstream:")
        for p in sorted(glob.glob(str(base / g))):
            path = Path(p)
            if path.is_file() and not path.name.endswith(_NOT_DATA) and path not in files:
                files.append(path)
    return files


def time_decoder(
    cls: Any, data: bytes, opts: dict[str, Any], runs: int
) -> tuple[float, float, int]:
    """Median wall and CPU seconds to decode ``data`` in CHUNK-byte feeds, and frames."""
    wall, cpu = [], []
    frames = 0
    for _ in range(runs):
        d = cls(**opts)
        t0, c0 = time.perf_counter(), time.process_time()
        for i in range(0, len(data), CHUNK):
            d.feed(data[i : i + CHUNK], 0.0)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        frames = d.stats.frames
    return statistics.median(wall), statistics.median(cpu), frames


def _row(name: str, size: str, frames: str, fps: str, mbs: str, cpu_fps: str, note: str) -> None:
    print(f"{name:15} {size:>9} {frames:>7} {fps:>10} {mbs:>7} {cpu_fps:>12}  {note}")


def bench_all(runs: int) -> None:
    _row("driver", "bytes", "frames", "frames/s", "MB/s", "CPU frames/s", "note")
    for name, globs, opts in TABLE:
        try:
            cls = _registry.decoder_class(name)
        except Exception as exc:  # another helper may still be writing it
            _row(name, "-", "-", "-", "-", "-", f"skipped: import failed ({type(exc).__name__})")
            continue
        files = fixture_files(globs)
        blob = b"".join(p.read_bytes() for p in files)
        if not blob:
            _row(name, "-", "-", "-", "-", "-", f"skipped: no fixture matches {globs}")
            continue
        reps = max(1, -(-MIN_BYTES // len(blob)))
        data = blob * reps
        try:
            wall, cpu, frames = time_decoder(cls, data, opts, runs)
        except Exception as exc:
            _row(name, "-", "-", "-", "-", "-", f"failed: {type(exc).__name__}: {exc}")
            continue
        fps, cfps = frames / wall, frames / cpu if cpu else float("inf")
        if name == "rdi_pd0":
            goal = "its goal: against dolfyn, below"
        elif max(fps, cfps) >= GOAL_FPS:
            goal = "OK"
        else:
            goal = f"below the {GOAL_FPS // 1000}k frames/s goal"
        note = f"{goal}; {reps} x {len(files)} file(s)"
        _row(name, str(len(data)), str(frames), f"{fps:.0f}", f"{len(data) / wall / 1e6:.2f}",
             f"{cfps:.0f}", note)  # fmt: skip


# --------------------------------------------------------------------------- PD0 vs dolfyn


def synthetic_pd0(n: int, cells: int) -> bytes:
    """``n`` ensembles with a ``cells``-cell profile and bottom track, made by the encoder."""
    from drivers.messages import DvlEnsemble, DvlWaterProfile
    from drivers.rdi_pd0 import encode_ensemble, make_bottom_track

    out = []
    t0 = 1_700_000_000.0
    for k in range(n):
        t = t0 + k * 0.2
        e = DvlEnsemble(
            t_rx=t, t_valid=t, ensemble_number=k + 1, coordinate_frame="earth",
            heading_deg=(k * 0.37) % 360, pitch_deg=1.5, roll_deg=-0.7, temperature_c=8.25,
            transducer_depth_m=120.5, sound_speed_mps=1490.0, salinity_ppt=35.0,
            pressure_dbar=121.3, rtc_unix=t, num_cells=cells, cell_size_m=1.0,
            bin1_distance_m=2.09,
        )  # fmt: skip
        bt = make_bottom_track(t, t, (0.5 + 0.001 * (k % 100), -0.2, 0.01), "earth", 25.0)
        v = [((k % 50) * 0.01, -0.1, 0.002 * c, 0.0) for c in range(cells)]
        prof = DvlWaterProfile(t, t, k + 1, "earth", 1.0, 2.09, tuple(v))
        out.append(encode_ensemble(e, bt, prof))
    return b"".join(out)


_DOLFYN_TIMER = """
import statistics, sys, time, warnings
warnings.filterwarnings("ignore")
import dolfyn
path, runs = sys.argv[1], int(sys.argv[2])
ts, cs = [], []
for _ in range(runs):
    t0, c0 = time.perf_counter(), time.process_time()
    ds = dolfyn.read(path)
    ts.append(time.perf_counter() - t0)
    cs.append(time.process_time() - c0)
print("RESULT", ds.sizes["time"], statistics.median(ts), statistics.median(cs))
"""


def dolfyn_python() -> Path | None:
    py = DOLFYN_VENV / "bin" / "python"
    ok = (
        py.exists()
        and subprocess.run([str(py), "-c", "import dolfyn"], capture_output=True).returncode == 0
    )
    if ok:
        return py
    print(f"creating {DOLFYN_VENV} (pip install {' '.join(DOLFYN_PIP)}) ...", flush=True)
    try:
        subprocess.run(["python3", "-m", "venv", str(DOLFYN_VENV)], check=True, capture_output=True)
        subprocess.run(
            [str(py), "-m", "pip", "install", "-q", *DOLFYN_PIP],
            check=True,
            capture_output=True,
            timeout=900,
        )
    except (subprocess.SubprocessError, OSError):
        return None
    return py if py.exists() else None


def dolfyn_rate(py: Path, path: Path, runs: int) -> tuple[int, float, float] | None:
    """(ensembles, median wall s, median CPU s) of dolfyn.read(path), in its own venv."""
    r = subprocess.run(
        [str(py), "-c", _DOLFYN_TIMER, str(path), str(runs)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    for line in r.stdout.splitlines():
        if line.startswith("RESULT"):
            _, n, wall, cpu = line.split()
            return int(n), float(wall), float(cpu)
    return None


def bench_pd0(runs: int, with_dolfyn: bool) -> None:
    from drivers.rdi_pd0 import Pd0Decoder

    with tempfile.TemporaryDirectory() as tmp:
        synth = Path(tmp) / "synthetic-20cell.pd0"
        synth.write_bytes(synthetic_pd0(5000, 20))
        cases = [("RDI_withBT.000 (17 cells + BT)", UPSTREAM / "pd0/RDI_withBT.000"),
                 ("synthetic (20 cells + BT)", synth)]  # fmt: skip
        py = dolfyn_python() if with_dolfyn else None
        if with_dolfyn and py is None:
            print("dolfyn not available")
        print()
        print("PD0 ensembles/s, navd vs dolfyn reading the same file (wall | CPU time)")
        print(f"{'file':32} {'ens':>5} {'navd':>15} {'dolfyn':>13} {'ratio':>11}  goal")
        for label, path in cases:
            wall, cpu, frames = time_decoder(Pd0Decoder, path.read_bytes(), {}, runs)
            rate, crate = frames / wall, frames / cpu
            res = dolfyn_rate(py, path, runs) if py is not None else None
            if res is not None and res[1] > 0 and res[2] > 0:
                d_rate, d_crate = res[0] / res[1], res[0] / res[2]
                d_s = f"{d_rate:6.0f} | {d_crate:6.0f}"
                r_s = f"{rate / d_rate:4.1f}x|{crate / d_crate:4.1f}x"
                ratio = max(rate / d_rate, crate / d_crate)
            else:
                d_s, r_s, ratio = "n/a", "n/a", None
            ok = ratio is not None and ratio >= GOAL_PD0_RATIO
            goal = "OK" if ok else f"below goal (>= {GOAL_PD0_RATIO:g}x dolfyn)"
            print(f"{label:32} {frames:>5} {rate:6.0f} | {crate:6.0f} {d_s:>13} {r_s:>11}  {goal}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="repetitions per figure (median; >= 5)")
    ap.add_argument("--no-dolfyn", action="store_true", help="skip the dolfyn comparison")
    args = ap.parse_args()
    runs = max(5, args.runs)
    bench_all(runs)
    bench_pd0(runs, not args.no_dolfyn)
    return 0


if __name__ == "__main__":
    sys.exit(main())
