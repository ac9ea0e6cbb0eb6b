"""The products whose bytes a refactoring must not change, as SHA-256 digests.

``tests/test_identity.py`` compares :func:`products` with ``tests/identity.json``; after a
change that is *meant* to alter an output, regenerate the file and say so in the commit::

    .venv/bin/python tests/identity.py --write

Products: ``navd decode`` (JSON Lines) of every real capture in ``../shared/upstream-data``
and every project fixture with the driver that reads it; a simulated dive (every file
``navd simulate`` writes); and the in-process replay of the bundled demo capture and of
that simulated dive with the fusion filter and with dead reckoning (track, smoothed track,
USBL fix decisions, every output target's bytes).
"""

from __future__ import annotations

import hashlib
import io
import json
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.upstream import UPSTREAM  # noqa: E402  (../shared/upstream-data or $NAVD_UPSTREAM_DATA)

GOLDEN = Path(__file__).with_name("identity.json")

#: (path relative to the data folder, driver, options): every file a driver reads
DECODE_INPUTS: list[tuple[str, str, dict[str, object]]] = [
    ("upstream/pd0/RDI_withBT.000", "rdi_pd0", {}),
    ("upstream/pd0/RDI_test01.000", "rdi_pd0", {}),
    ("upstream/pd0/RDI_7f79.000", "rdi_pd0", {}),
    ("upstream/pd0/winriver02.PD0", "rdi_pd0", {}),
    ("upstream/vendors/whoi-rdi-pd0-pass.bin", "rdi_pd0", {}),
    ("upstream/vendors/whoi-rdi-pd0-fail.bin", "rdi_pd0", {}),
    ("upstream/vendors/whoi-rdi-pd0-badsoundspeed.bin", "rdi_pd0", {}),
    ("upstream/vendors/whoi-rdi-pd0-pioneer.bin", "rdi_pd0", {}),
    ("upstream/vendors/whoi-paroscientific.log", "paroscientific", {}),
    ("upstream/xbus/testdata_1/output.bin", "xsens_mtdata2", {}),
    ("upstream/xbus/testdata_5/output.bin", "xsens_mtdata2", {}),
    ("upstream/xbus/testdata_1/outputconfig.bin", "xsens_mtdata2", {}),
    ("upstream/nmea/hemi.log", "nmea", {}),
    ("upstream/nmea/rst39.log", "nmea", {}),
    ("upstream/nmea/saab-r4.log", "nmea", {}),
    ("upstream/nmea/skytraq-dgps.log", "nmea", {}),
    ("upstream/nmea/ublox-zed-f9p-nmea.log", "nmea", {}),
    ("upstream/vendors/ixblue-gaps.log", "posidonia", {}),
    ("upstream/vendors/kongsberg-hipap.log", "nmea", {}),
    ("upstream/vendors/kongsberg-hipap.log", "kongsberg", {}),
    ("upstream/vendors/sonardyne-ranger2.log", "sonardyne", {"utm_zone": 30}),
    ("upstream/vendors/ixblue-phins-standard.log", "phins", {}),
    ("fixtures/kongsberg/kongsberg-all-coordinates.txt", "kongsberg", {"utm_zone": 31}),
    ("fixtures/sonardyne/sonardyne-track.txt", "sonardyne", {"utm_zone": 31}),
    ("fixtures/phins/phins-aligned-cycles.txt", "phins", {}),
    ("fixtures/pd6/dvl-pd6-bottomlock-loss.txt", "rdi_pd6", {}),
    ("fixtures/pd6/dvl-pd6-startup-garbage.txt", "rdi_pd6", {}),
    ("fixtures/pd6/dvl-pd6-waterlinked-example.txt", "rdi_pd6", {}),
    ("fixtures/posidonia/usbl-manual-examples.txt", "posidonia", {}),
    ("fixtures/posidonia/usbl-mixed-ship-transponders.txt", "posidonia", {}),
    ("fixtures/posidonia/usbl-ptsag-badck.txt", "posidonia", {}),
    ("fixtures/posidonia/usbl-ptsag-nochecksum.txt", "posidonia", {}),
    ("fixtures/posidonia/usbl-startup-garbage.txt", "posidonia", {}),
    ("fixtures/depth/paros-p4-continuous.txt", "paroscientific", {}),
    ("fixtures/depth/depth-startup-garbage.txt", "paroscientific", {}),
    ("fixtures/depth/valeport-pvips2.txt", "valeport", {}),
    ("upstream/vendors/whoi-nortek-dvl1000-pass.bin", "nortek", {}),
    ("upstream/vendors/whoi-nortek-dvl1000-fail.bin", "nortek", {}),
    ("upstream/vendors/whoi-nortek-dvl1000-badsoundspeed.bin", "nortek", {}),
    ("fixtures/nortek/nortek-dvl1000-bottomtrack.bin", "nortek", {}),
    ("fixtures/nortek/nortek-dvl1000-startup-garbage.bin", "nortek", {}),
    ("fixtures/nortek/nortek-pnor-examples.txt", "nortek_nmea", {}),
    ("fixtures/nortek/nortek-pnor-dive.txt", "nortek_nmea", {}),
    ("fixtures/waterlinked/waterlinked-serial-examples.txt", "waterlinked", {}),
    ("fixtures/waterlinked/waterlinked-serial-dive.txt", "waterlinked", {}),
    ("fixtures/waterlinked/waterlinked-json-examples.jsonl", "waterlinked_json", {}),
    ("fixtures/waterlinked/waterlinked-json-dive.jsonl", "waterlinked_json", {}),
]


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _path(rel: str) -> Path | None:
    head, _, rest = rel.partition("/")
    base = UPSTREAM if head == "upstream" else ROOT / head
    p = base / rest
    return p if p.is_file() else None


def decode_products() -> Iterator[tuple[str, str]]:
    import drivers
    from navd.decode import PLAIN_CHUNK, decode_stream

    for rel, driver, options in DECODE_INPUTS:
        p = _path(rel)
        if p is None:
            continue
        data = p.read_bytes()
        out = io.StringIO()
        chunks = ((data[i : i + PLAIN_CHUNK], 0.0) for i in range(0, len(data), PLAIN_CHUNK))
        decode_stream(drivers.make_decoder(driver, **options), chunks, out)
        yield f"decode {rel} {driver}", _sha(out.getvalue().encode())


#: output targets added to a replay so every formatter's bytes are pinned
OUTPUTS_YAML = """
outputs:
  max_rate_hz: 10.0
  targets:
    - {name: nmea, format: nmea, transport: udp, host: 127.0.0.1, port: 1,
       sentences: [GGA, RMC, ZDA, HDT, VTG, GST]}
    - {name: json, format: json, transport: udp, host: 127.0.0.1, port: 2}
"""


def replay_products(capture: Path, config_text: str, label: str) -> Iterator[tuple[str, str]]:
    from navd.config import parse_config
    from navd.replay.inprocess import replay_in_process
    from navd.replay.input import build_config, open_input
    from navd.tracks import track_csv, usbl_fixes_csv

    for kind in ("fusion", "dead_reckoning"):
        with tempfile.TemporaryDirectory() as tmp:
            cfg_path = Path(tmp) / "navd.yaml"
            assert "kind: fusion" in config_text  # the demo config names its filter
            text = config_text.replace("kind: fusion", f"kind: {kind}") + OUTPUTS_YAML
            parse_config(text, str(cfg_path))  # fail early on a bad test config
            cfg_path.write_text(text)
            inp = open_input(capture)
            cfg = build_config(inp, str(cfg_path))
            res = replay_in_process(cfg, inp.chunks(), smooth=(kind == "fusion"))
        tag = f"replay {label} {kind}"
        yield f"{tag} track", _sha(track_csv(res.solutions).encode())
        if res.smoothed is not None:
            yield f"{tag} smoothed", _sha(track_csv(res.smoothed).encode())
        records = res.fix_records or res.usbl_fixes
        yield f"{tag} usbl-fixes", _sha(usbl_fixes_csv(records, res.usbl_fixes).encode())
        for name, data in sorted(res.outputs.items()):
            yield f"{tag} output {name}", _sha(bytes(data))
        stats = json.dumps(res.stats, sort_keys=True)
        yield f"{tag} decoder-stats", _sha(stats.encode())
        if res.dr_solutions is not None:
            yield f"{tag} dr-beside", _sha(track_csv(res.dr_solutions).encode())


def simulate_products() -> Iterator[tuple[str, str]]:
    from navd.simulate.scenario import load_scenario, run_scenario

    scn = load_scenario(ROOT / "config" / "scenarios" / "demo.yaml")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sim"
        run_scenario(scn, out)
        for f in sorted(out.iterdir()):
            yield f"simulate demo {f.name}", _sha(f.read_bytes())
        text = (ROOT / "fixtures" / "sim" / "demo" / "navd.yaml").read_text()
        yield from replay_products(out, text, "simulated-demo")


def bundled_products() -> Iterator[tuple[str, str]]:
    demo = ROOT / "fixtures" / "sim" / "demo"
    yield from replay_products(demo, (demo / "navd.yaml").read_text(), "fixture-demo")


SECTIONS: dict[str, Callable[[], Iterator[tuple[str, str]]]] = {
    "decode": decode_products,
    "bundled": bundled_products,
    "simulate": simulate_products,
}


def products(sections: tuple[str, ...] = tuple(SECTIONS)) -> dict[str, str]:
    """``{"<section>: <product>": sha256}`` of the chosen sections."""
    return {f"{s}: {name}": digest for s in sections for name, digest in SECTIONS[s]()}


def load_golden() -> dict[str, str]:
    doc: dict[str, str] = json.loads(GOLDEN.read_text())
    return doc


if __name__ == "__main__":
    got = products()
    if "--write" in sys.argv:
        GOLDEN.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
        print(f"wrote {len(got)} digests to {GOLDEN}")
    else:
        want = load_golden()
        bad = sorted(k for k in set(got) | set(want) if got.get(k) != want.get(k))
        for k in bad:
            print(f"differs: {k}")
        print(f"{len(got) - len(bad)} of {len(got)} identical")
        sys.exit(1 if bad else 0)
