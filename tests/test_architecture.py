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


def test_recovery_imports_hil_only_in_cli():
    for path, mods in top_levels("recovery").items():
        rel = path.relative_to(ROOT / "recovery")
        if rel.parts[0] == "cli":
            continue
        assert "hil" not in mods, f"{path} imports hil"


def imports_of(path: Path, package: str) -> set[str]:
    """The modules of ``package`` (dotted, e.g. "recovery.offline") that ``path`` imports."""
    return {m for m in imported_modules(path) if m == package or m.startswith(package + ".")}


def test_offline_tools_never_import_the_simulator():
    # a real carrier records, replays and tunes without the hil package
    for path, mods in top_levels("recovery/offline").items():
        assert "hil" not in mods, f"{path} imports hil"


def test_keypoint_run_time_never_imports_offline_code():
    for path in (ROOT / "recovery" / "keypoints").rglob("*.py"):
        found = imports_of(path, "recovery.offline")
        assert not found, f"{path} imports {found}"


def test_run_time_system_never_imports_offline_tools():
    # offline tools (recordings, replay, evaluation) are used by the CLI, the benchmarks and
    # training, never by the run-time system itself
    for path in (ROOT / "recovery").rglob("*.py"):
        rel = path.relative_to(ROOT / "recovery")
        if rel.parts[0] in ("cli", "offline", "benchmarks", "kpnet"):
            continue
        found = imports_of(path, "recovery.offline")
        assert not found, f"{path} imports {found}"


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


# ---------------------------------------------------------------- one of each basic thing
PACKAGES = ("recovery", "estimators", "guidance", "hil")


def definitions(kind: type, name: str) -> list[str]:
    """``path:line`` of every top-level or nested definition ``name`` of ``kind`` (ast.FunctionDef
    or ast.ClassDef) in the packages."""
    found = []
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, kind) and node.name == name:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    return found


def test_at_most_two_angle_wraps():
    # estimators/angles.py for estimators and recovery; guidance keeps its own (it imports
    # neither)
    assert len(definitions(ast.FunctionDef, "wrap_angle")) <= 2, definitions(ast.FunctionDef,
                                                                            "wrap_angle")


@pytest.mark.parametrize("name", ["CameraModel", "TrackCommand", "GroundSolve"])
def test_one_class_of_each(name):
    assert len(definitions(ast.ClassDef, name)) == 1, definitions(ast.ClassDef, name)


def test_one_class_projects_through_the_lens():
    # cv2's projection is the reference of the tests only; the code projects with
    # estimators.camera.CameraModel (analytic, with Jacobians)
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            assert "projectPoints(" not in text, f"{path} calls cv2's projectPoints"
            assert "def distort_one" not in text or path.name == "camera.py", path


def test_recovery_system_is_a_thin_adapter():
    # the named parts live in recovery/loop/ and recovery/components.py
    lines = (ROOT / "recovery" / "system.py").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 200, len(lines)
