"""What the wheel installs: the four packages and the shipped data, never tests/."""

import tomllib
from pathlib import Path

from setuptools import find_packages

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_installs_only_the_four_packages():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    include = config["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = find_packages(where=str(ROOT), include=include)
    assert {p.split(".")[0] for p in packages} == {"recovery", "estimators", "guidance", "hil"}
    assert "recovery.can" in packages and "hil.render" in packages


def test_shipped_data_is_package_data():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = config["tool"]["setuptools"]["package-data"]["recovery"]
    shipped = {p.relative_to(ROOT / "recovery") for pattern in patterns
               for p in (ROOT / "recovery").glob(pattern)}
    for needed in ("data/default.toml", "data/ugv.dbc", "data/models/SHA256SUMS",
                   "data/models/ugv_kpnet_star.onnx",
                   "data/checkpoints/ugv_kpnet_star_dr.pt"):   # what a fine-tune starts from
        assert Path(needed) in shipped, needed
