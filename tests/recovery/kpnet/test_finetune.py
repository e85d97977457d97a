"""Fine-tuning on a few labelled frames: one run, and leave-one-out, on a tiny set."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch", reason="torch (the train extra) is not installed")

from recovery.kpnet.finetune import leave_one_out, shipped_zoom  # noqa: E402
from recovery.kpnet.model import UGVKPNet, build_model, spec_for, widen  # noqa: E402
from tests.recovery.kpnet.conftest import write_tiny_coco  # noqa: E402


@pytest.fixture(scope="module")
def sim_checkpoint(tmp_path_factory):
    """A 'sim-pretrained' star checkpoint (random weights: only the plumbing is tested)."""
    torch.manual_seed(0)
    model = build_model("star")
    path = tmp_path_factory.mktemp("ck") / "sim.pt"
    torch.save({"model": model.state_dict(), "spec": model.spec.to_dict(), "elapsed_s": 0.0},
               path)
    return path


def test_finetune_cli_writes_a_model_that_loads(tmp_path, sim_checkpoint, capsys):
    from recovery.cli import main
    from recovery.keypoints.detector import KeypointDetector
    data = write_tiny_coco(tmp_path / "real", n=3)
    out = tmp_path / "ft"
    assert main(["finetune", "--data", str(data), "--init", str(sim_checkpoint), "--out",
                 str(out), "--epochs", "1", "--threads", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    det = KeypointDetector(result["onnx"], threads=1, sha256=None)
    assert det.info.variant == "star"
    ck = torch.load(out / "last.pt", weights_only=False)
    assert ck["config"]["init"] == str(sim_checkpoint)   # it started from the given weights
    assert ck["config"]["lr"] == pytest.approx(3e-4)


def test_leave_one_out_scores_every_frame_once(tmp_path, sim_checkpoint):
    data = write_tiny_coco(tmp_path / "real", n=3, seed=4)
    result = leave_one_out(data, sim_checkpoint, tmp_path / "loo", threads=1, epochs=1,
                           epoch_size=8)
    assert [f["image"] for f in result["folds"]] == ["000000.png", "000001.png", "000002.png"]
    for fold in range(3):
        train = json.loads((tmp_path / "loo" / f"fold{fold}" / "train.json").read_text())
        test = json.loads((tmp_path / "loo" / f"fold{fold}" / "test.json").read_text())
        assert len(train["images"]) == 2 and len(test["images"]) == 1
        assert test["images"][0]["id"] not in {im["id"] for im in train["images"]}
    assert result["summary"]["finetuned"]["n"] == 3
    assert result["zoom"] == shipped_zoom() and result["zoom"]["zoom_small_px"] > 0  # as run live
    assert all(f[name]["zoom_stats"]["frames"] == f[name]["zoom_out_stats"]["frames"] == 1
               for f in result["folds"]
               for name in ("pretrained", "finetuned"))   # every scored frame went through it


def test_leave_one_out_runs_the_detector_with_the_zoom_given(tmp_path, sim_checkpoint,
                                                            monkeypatch):
    import recovery.keypoints.detector as detector_module
    made = []
    real = detector_module.KeypointDetector

    def spy(*args, **kwargs):
        made.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(detector_module, "KeypointDetector", spy)
    data = write_tiny_coco(tmp_path / "real", n=2, seed=3)
    result = leave_one_out(data, sim_checkpoint, tmp_path / "loo", threads=1, epochs=1,
                           epoch_size=8, zoom={"zoom_small_px": 0})
    assert result["zoom"] == {**shipped_zoom(), "zoom_small_px": 0}
    assert len(made) == 4 and all(k["zoom_small_px"] == 0 and
                                  k["zoom_factor"] == shipped_zoom()["zoom_factor"]
                                  for k in made)


def test_leave_one_out_refuses_a_bad_zoom_before_training(tmp_path, sim_checkpoint):
    data = write_tiny_coco(tmp_path / "real", n=2)
    for zoom, says in (({"zoom_px": 30}, "keys among"), ({"zoom_factor": 0.5}, "zoom_factor"),
                       ({"zoom_max_passes": "three"}, "zoom: ")):
        with pytest.raises(ValueError, match=says):
            leave_one_out(data, sim_checkpoint, tmp_path / "loo", threads=1, zoom=zoom)
        assert not (tmp_path / "loo").exists()


def test_finetune_keeps_the_architecture_of_a_wider_checkpoint(tmp_path):
    """A checkpoint of a network the variant's defaults do not build (x 1.5 channels, one
    stage; e.g. the shipped star-dr-wide) fine-tunes into the same network."""
    from recovery.keypoints.detector import KeypointDetector
    from recovery.kpnet.finetune import finetune
    torch.manual_seed(0)
    model = UGVKPNet(widen(spec_for("star", stages=1), 1.5))
    init = tmp_path / "wide.pt"
    torch.save({"model": model.state_dict(), "spec": model.spec.to_dict()}, init)
    data = write_tiny_coco(tmp_path / "real", n=2, seed=6)
    onnx = finetune(data, init, tmp_path / "ft", threads=1, epochs=1, epoch_size=8)
    ck = torch.load(tmp_path / "ft" / "last.pt", weights_only=False)
    assert ck["spec"] == model.spec.to_dict()
    assert (ck["config"]["width"], ck["config"]["stages"]) == (1.5, 1)
    assert KeypointDetector(str(onnx), threads=1, sha256=None).info.variant == "star"


def test_finetune_takes_a_shipped_models_assembly_thresholds(tmp_path, sim_checkpoint, capsys):
    """--assembler-from star-dr: the fine-tuned ONNX carries the thresholds tuned for the
    shipped weights (not the library's defaults); a bad --assembler is named, before training."""
    from recovery.cli import main
    from recovery.keypoints.detector import KeypointDetector
    from recovery.keypoints.model import resolve_model
    data = write_tiny_coco(tmp_path / "real", n=2)
    out = tmp_path / "ft"
    assert main(["finetune", "--data", str(data), "--init", str(sim_checkpoint), "--out",
                 str(out), "--epochs", "1", "--threads", "1", "--assembler-from", "star-dr",
                 "--json"]) == 0
    onnx = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["onnx"]
    tuned = KeypointDetector(onnx, threads=1, sha256=None).assembler.params()
    shipped = KeypointDetector(resolve_model("star-dr"), threads=1).assembler.params()
    assert tuned == shipped and tuned["peak_threshold"] == 0.2   # the library's default: 0.4
    for bad, says in (('{"no_such": 1}', "assembler: "), ('{"stride": 4}', "'stride' is the "),
                      ('{"peak_threshold": -1}', "assembler: "), ("{no json", "is not JSON")):
        assert main(["finetune", "--data", str(data), "--init", str(sim_checkpoint), "--out",
                     str(tmp_path / "bad"), "--assembler", bad]) == 2, bad
        assert says in capsys.readouterr().err and not (tmp_path / "bad").exists()
    assert main(["finetune", "--data", str(data), "--init", str(sim_checkpoint), "--out",
                 str(tmp_path / "bad"), "--assembler-from", "star"]) == 2
    assert "carries no assembly thresholds" in capsys.readouterr().err


def test_finetune_refuses_a_file_that_is_not_a_checkpoint(tmp_path, capsys):
    from recovery.cli import main
    bad = tmp_path / "bad.pt"
    torch.save({"weights": 1}, bad)
    data = write_tiny_coco(tmp_path / "real", n=2)
    assert main(["finetune", "--data", str(data), "--init", str(bad), "--out",
                 str(tmp_path / "o")]) == 2
    assert "not a UGV-KPNet checkpoint" in capsys.readouterr().err


def test_leave_one_out_finds_images_beside_the_original_file(tmp_path, sim_checkpoint,
                                                             monkeypatch):
    """The folds' COCO files are written elsewhere; their images are still found (the real
    labels name their images relative to their own folder)."""
    data = write_tiny_coco(tmp_path / "real", n=2, seed=5)
    monkeypatch.chdir(tmp_path)
    result = leave_one_out(data, sim_checkpoint, "loo", threads=1, epochs=1, epoch_size=8)
    assert len(result["folds"]) == 2
