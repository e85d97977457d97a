"""tools/probes/ceiling.py: the IoU-ceiling table of a labelled set at given corner errors."""

import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_ceiling_falls_with_the_corner_error(capsys):
    spec = importlib.util.spec_from_file_location("ceiling", ROOT / "tools/probes/ceiling.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.main([str(ROOT / "tests/data/real_ugv/labels.json"), "--dist", "1", "8"])
    lines = capsys.readouterr().out.strip().splitlines()
    overall = [float(re.search(r"all +([0-9.]+) %", line).group(1)) for line in lines]
    assert lines[0].startswith("1.00 px") and lines[1].startswith("8.00 px")
    # the real UGVs are 45-100 px across: 1 px errors keep IoU > 0.8, 8 px ones mostly do not
    assert overall[0] == 100.0 and overall[1] < 50.0
