"""tools/protocol.py, the transfer protocol's developer tool: its result parsing, table and
sweep configuration (the render, score and sweep runs themselves are the CLI's, tested there)."""

import importlib.util
import json
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def protocol(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("protocol", ROOT / "tools" / "protocol.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "EVAL", tmp_path / "eval")
    monkeypatch.setattr(module, "DATA", tmp_path / "data")
    (tmp_path / "eval").mkdir()
    return module


def _row(precision: float, recall: float) -> dict:
    return {"precision": precision, "recall": recall, "dist_px": 1.234,
            "corner_check": {"found": 2, "n_gt": 4, "false_ugvs": 1},
            "by_size": {"<20": {"recall": 0.5}, ">70": {"recall": 0.25}}}


def test_last_json_takes_the_last_object_line(protocol, tmp_path):
    f = tmp_path / "eval" / "a.txt"
    f.write_text("progress\n" + json.dumps({"n": 1}) + "\nlog line\n" + json.dumps({"n": 2})
                 + "\n", encoding="utf-8")
    assert protocol._last_json(f) == {"n": 2}
    f.write_text("{not json\n", encoding="utf-8")
    assert protocol._last_json(f) is None
    assert protocol._last_json(tmp_path / "missing.txt") is None


def test_table_names_each_band_and_marks_what_is_missing(protocol, tmp_path, capsys):
    (tmp_path / "eval" / "m_real.txt").write_text(json.dumps(_row(1.0, 0.75)) + "\n",
                                                 encoding="utf-8")
    (tmp_path / "eval" / "sweep_m_s0.txt").write_text(json.dumps(
        {"docked": 39, "n": 40, "failed_runs": {"35": "calibration failed"}}) + "\n",
        encoding="utf-8")
    protocol.table(["m", "other"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "| set | m | other |"
    real = next(line for line in lines if line.startswith("| real |"))
    assert "100.0 / 75.0, 1.23 px; 2/4 within 8 px (1 false); bands <20 50.0, >70 25.0" in real
    assert real.endswith("| - |")
    assert "| ho_mount | - | - |" in lines
    assert "| sweep seed 0 | 39 / 40 docked (run 35: calibration failed) | - |" in lines


def test_score_refuses_sets_not_rendered(protocol):
    with pytest.raises(SystemExit, match="ho_mount"):
        protocol.score("star-dr", "x", ["ho_mount"], jobs=1)


@pytest.mark.parametrize("assembler, zoom", [(None, None), ('{"complete_threshold": 0.2}', None),
                                             (None, '{"zoom_factor": 1.6}')])
def test_score_runs_eval_per_set_with_the_settings_given(protocol, monkeypatch, assembler,
                                                         zoom):
    calls = []
    monkeypatch.setattr(protocol, "set_path", lambda s: ROOT / "README.md")  # any existing file
    monkeypatch.setattr(protocol, "recovery", lambda *a, out=None: calls.append((a, out)) or 0)
    protocol.score("star-dr", "x", ["ho_mount", "real"], jobs=1, assembler=assembler, zoom=zoom)
    assert [out.name for _, out in calls] == ["x_ho_mount.txt", "x_real.txt"]
    for (args, _), s in zip(calls, ["ho_mount", "real"], strict=True):
        assert args[:2] == ("eval", "--data") and "--json" in args
        assert args[args.index("--matches") + 1] == str(protocol.matches_path("x", s))
        for flag, value in (("--assembler", assembler), ("--zoom", zoom)):
            if value:
                assert args[args.index(flag) + 1] == value
            else:
                assert flag not in args


def _write_outcomes(protocol, name: str, s: str, found: list[bool], false: int = 0) -> None:
    lines = [{"image_id": k, "ugvs": [{"found": f}], "false": false if k == 0 else 0}
             for k, f in enumerate(found)]
    protocol.matches_path(name, s).write_text(
        "".join(json.dumps(x) + "\n" for x in lines), encoding="utf-8")


def test_compare_pairs_the_ugvs_per_set_and_pooled(protocol, capsys):
    sets = list(protocol.POOLED)
    for k, s in enumerate(sets):   # B finds one more UGV than A in every set but the first
        base = [True] * 5 + [False] * 5
        _write_outcomes(protocol, "a", s, base, false=1)
        _write_outcomes(protocol, "b", s, base[:5] + [k > 0] + [False] * 4)
    protocol.compare("a", "b", sets)
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("| set | UGVs | R a % | R b % |")
    rows = {line.split(" | ")[0].lstrip("| "): line.split(" | ") for line in out[2:]}
    assert list(rows) == [*sets, "held-out pooled", "pooled without appearance"]
    rest = [s for s in sets if not s.startswith("ho_appearance")]
    assert rows["pooled without appearance"][1] == str(10 * len(rest))
    assert rows[sets[0]][1:4] == ["10", "50.0", "50.0"]
    assert rows[sets[1]][1:4] == ["10", "50.0", "60.0"]
    pooled = rows["held-out pooled"]
    n, more = len(sets), len(sets) - 1
    assert pooled[1:4] == [str(10 * n), "50.0", f"{100 * (5 * n + more) / (10 * n):.1f}"]
    assert pooled[5:7] == ["0", str(more)] and pooled[-1].strip(" |") == f"{n} / 0"
    assert float(pooled[7]) == pytest.approx(2 / 2**more, rel=1e-3)   # all discordant for B


def test_compare_asks_for_a_rescore_without_outcomes(protocol):
    _write_outcomes(protocol, "new", "ho_mount", [True])
    with pytest.raises(SystemExit, match="old on ho_mount, real: .*--name old --sets ho_mount real"
                       ) as err:
        protocol.compare("old", "new", ["ho_mount", "real"])
    assert "new on real" in str(err.value) and "new on ho_mount" not in str(err.value)


def test_sweep_config_runs_the_model_under_test(protocol, tmp_path):
    model = tmp_path / "cand.onnx"
    model.write_bytes((ROOT / "recovery/data/models/ugv_kpnet_star_dr.onnx").read_bytes())
    cfg = protocol.sweep_config(str(model), "cand", cfg_dir=tmp_path / "cfg")
    detector = tomllib.loads(cfg.read_text(encoding="utf-8"))["detector"]
    assert detector["model"] == str(model.resolve()) and detector["threads"] == 1
    named = tomllib.loads(protocol.sweep_config("star-dr-wide", "wide", cfg_dir=tmp_path / "cfg")
                          .read_text(encoding="utf-8"))["detector"]
    assert named["model"] == "star-dr-wide"
    assert named["zoom_factor"] == detector["zoom_factor"] != 1.6
    zoomed = tomllib.loads(protocol.sweep_config("star-dr-wide", "z", cfg_dir=tmp_path / "cfg",
                                                 zoom='{"zoom_factor": 1.6}')
                           .read_text(encoding="utf-8"))["detector"]
    assert zoomed["zoom_factor"] == 1.6 and zoomed["model"] == "star-dr-wide"


def test_sweep_config_that_does_not_load_is_refused(protocol, tmp_path):
    with pytest.raises(SystemExit, match="does not load"):
        protocol.sweep_config("no-such-model", "bad", cfg_dir=tmp_path / "cfg")
