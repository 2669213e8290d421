"""One-way packages: `identification` uses `mboreplay`, never the reverse (the CLI wires both)."""

from __future__ import annotations

import ast
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import mboreplay

ROOT = Path(mboreplay.__file__).resolve().parent
WIRING = ("mboreplay.cli", "mboreplay.__main__")  # the CLI may import identification


def _library_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages([str(ROOT)], "mboreplay.")]
    return ["mboreplay", *(n for n in names if not n.startswith(WIRING))]


def test_importing_every_library_module_imports_no_identification() -> None:
    modules = _library_modules()
    assert "mboreplay.params" in modules and "mboreplay.sim.truth" in modules
    code = (
        "import importlib, json, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'identification')))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(proc.stdout) == []


def test_no_library_module_imports_identification_even_lazily() -> None:
    """Imports inside functions too (a fresh interpreter only sees the module-level ones)."""
    found = []
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        if ".".join(rel.parts).startswith(WIRING):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = (
                [a.name for a in node.names] if isinstance(node, ast.Import)
                else [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            )
            found += [f"{rel}: {n}" for n in names if n.split(".")[0] == "identification"]
    assert found == []


def test_identification_registers_its_configuration_section(tmp_path: Path) -> None:
    """[identify] comes from identification's entry point, loaded only when a file needs it."""
    cfg = tmp_path / "mboreplay.toml"
    cfg.write_text('[identify]\nsolver = "scs"\ntie = true\n')
    bad = tmp_path / "bad.toml"
    bad.write_text("[identifyy]\nx = 1\n")
    code = (
        "import json, sys\n"
        "from mboreplay.config import DEFAULTS, load_config\n"
        "from mboreplay.errors import ConfigError\n"
        "plain = load_config(cwd=__import__('pathlib').Path('/'))\n"
        "untouched = 'identification' not in sys.modules and 'identify' not in DEFAULTS\n"
        f"after = load_config({str(cfg)!r})['identify']\n"
        "try:\n"
        f"    load_config({str(bad)!r})\n"
        "except ConfigError as err:\n"
        "    unknown = str(err)\n"
        "print(json.dumps([untouched, 'identification' in sys.modules, after, unknown]))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    untouched, loaded, after, unknown = json.loads(proc.stdout)
    assert untouched and loaded  # imported only once a file had a section mboreplay lacks
    assert after["solver"] == "SCS" and after["tie"] is True and after["method"] == "geometric"
    assert "unknown section [identifyy]" in unknown and "identify" in unknown
