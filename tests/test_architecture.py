"""The map of docs/architecture.md, checked: which room may import which."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out.add(node.module)
    return out


def test_drivers_is_a_leaf_package() -> None:
    """drivers/ (protocols, the message vocabulary, seawater) never imports navd/."""
    bad = {
        str(p.relative_to(ROOT)): sorted(m for m in imported_modules(p) if m.startswith("navd"))
        for p in sorted((ROOT / "drivers").rglob("*.py"))
    }
    assert {k: v for k, v in bad.items() if v} == {}


def loaded_after(module: str) -> set[str]:
    code = f"import sys, {module}; print('\\n'.join(sorted(sys.modules)))"
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return set(r.stdout.split())


def test_config_and_sources_load_neither_numpy_nor_the_filter() -> None:
    for module in ("navd.config", "navd.sources"):
        loaded = loaded_after(module)
        heavy = {m for m in loaded if m.split(".")[0] == "numpy" or m.startswith(
            ("navd.fusion", "navd.tracker"))}
        assert not heavy, f"importing {module} loads {sorted(heavy)[:5]}"


def test_a_command_imports_its_own_module_only_and_mavlink_when_asked() -> None:
    """``navd replay`` does not pay for the simulator's, the calibration's or pymavlink's
    imports (11 MB and ~20 ms of its dialect: a formatter's module is imported when a
    target of its format is built)."""
    code = ("import sys; from navd import cli; cli.build_parser('replay'); "
            "import navd.pipeline, navd.daemon; print(' '.join(sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=True, cwd=ROOT)
    loaded = set(r.stdout.split())
    assert "navd.replay.cli" in loaded
    heavy = {m for m in loaded if m.startswith(("navd.simulate", "navd.calibrate",
                                                "navd.report", "pymavlink"))}
    assert not heavy, sorted(heavy)[:5]
    code = ("import sys; from navd.outputs import MavlinkFormatter as M; "
            "print(M.__module__, 'pymavlink' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=True, cwd=ROOT)
    assert r.stdout.split() == ["navd.outputs.mavlink", "True"]


def test_one_declaration_of_each_config_and_message_class() -> None:
    names: dict[str, list[str]] = {}
    for p in sorted([*(ROOT / "navd").rglob("*.py"), *(ROOT / "drivers").rglob("*.py")]):
        for node in ast.parse(p.read_text()).body:
            if isinstance(node, ast.ClassDef):
                names.setdefault(node.name, []).append(str(p.relative_to(ROOT)))
    twice = {k: v for k, v in names.items() if len(v) > 1 and not k.startswith("_")}
    assert twice == {}
