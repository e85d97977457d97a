"""The package boundaries of docs/architecture.md, checked on the source."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def top_levels(package: str) -> dict[Path, set[str]]:
    return {p: {m.split(".")[0] for m in imported_modules(p)}
            for p in (ROOT / package).rglob("*.py")}


@pytest.mark.parametrize("package", ["estimators", "guidance"])
def test_cores_import_neither_recovery_nor_hil(package):
    for path, mods in top_levels(package).items():
        assert not mods & {"recovery", "hil"}, f"{path} imports {mods & {'recovery', 'hil'}}"


def test_recovery_imports_hil_only_in_cli_and_benchmarks():
    for path, mods in top_levels("recovery").items():
        rel = path.relative_to(ROOT / "recovery")
        if rel.parts[0] in ("cli", "benchmarks"):
            continue
        assert "hil" not in mods, f"{path} imports hil"


def test_runtime_never_imports_torch():
    for path, mods in top_levels("recovery").items():
        rel = path.relative_to(ROOT / "recovery")
        if rel.parts[0] == "kpnet" or rel.name in ("train.py", "export.py"):
            continue
        assert "torch" not in mods, f"{path} imports torch"


def test_package_import_is_light():
    code = ("import sys, recovery, recovery.config, recovery.geometry, recovery.cli; "
            "recovery.cli.build_parser(); "
            "heavy = {'onnxruntime', 'gtsam', 'casadi', 'torch', 'hil'} & set(sys.modules); "
            "assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_cli_help_lists_every_subcommand():
    out = subprocess.run([sys.executable, "-m", "recovery", "--help"], check=True,
                         capture_output=True, text=True, cwd=ROOT).stdout
    for name in ("demo", "detect", "eval", "render", "train", "export", "replay", "tune",
                 "sweep", "hil", "bench"):
        assert name in out
