"""Data roots are never overwritten, and an evaluation scores what its record says: the split it
names, a protocol of its own task, and a protocol name that shows every changed key."""

from __future__ import annotations

import logging

import hydra
import pytest

from handkit.cli.eval import evaluate
from handkit.cli.train import train
from tests.conftest import compose_config
from tests.test_train_eval_report import TINY


def _datamodule(overrides, tmp_path):
    cfg = compose_config("train", overrides, tmp_path / "run")
    return hydra.utils.instantiate(cfg.data, _convert_="all")


# ------------------------------------------------------------------ data.root
def test_a_missing_folder_dataset_is_an_error_even_with_the_cpu_preset(tmp_path):
    typo = tmp_path / "typo"
    dm = _datamodule(["data=pose3d_folder", f"data.root={typo}", "preset=cpu"], tmp_path)
    with pytest.raises(FileNotFoundError, match="not a handkit dataset"):
        dm.prepare_data()
    assert not typo.exists()
    dm = _datamodule(["experiment=det_handdetnet", "data=detection_folder", f"data.root={typo}", "preset=cpu"], tmp_path)
    with pytest.raises(FileNotFoundError, match="not a handkit dataset"):
        dm.prepare_data()
    assert not typo.exists()


@pytest.mark.parametrize("data", [["data=synth_crops", "data.synth.n=4"], ["data=pose3d_folder"]])
def test_a_folder_without_manifest_is_never_replaced(tmp_path, data):
    raw = tmp_path / "raw_download"
    raw.mkdir()
    (raw / "image_0001.png").write_bytes(b"not really a png")
    dm = _datamodule([*data, f"data.root={raw}", "preset=cpu"], tmp_path)
    with pytest.raises((FileExistsError, FileNotFoundError), match="no manifest.json"):
        dm.prepare_data()
    assert sorted(p.name for p in raw.iterdir()) == ["image_0001.png"]


def test_synthetic_configs_generate_into_an_absent_folder_and_say_so(tmp_path, caplog):
    root = tmp_path / "fresh"
    dm = _datamodule(["preset=cpu", f"data.root={root}", "data.synth.n=3", "data.synth.image_size=32"], tmp_path)
    with caplog.at_level(logging.WARNING):
        dm.prepare_data()
    assert (root / "manifest.json").is_file()
    assert any("generating 3 synthetic crops" in r.getMessage() for r in caplog.records)


# ------------------------------------------------------------------ evaluation
@pytest.fixture(scope="module")
def pose_ckpt(tmp_path_factory, synth_crops):
    out = tmp_path_factory.mktemp("pose_run")
    train(compose_config("train", ["experiment=pose3d_baseline", f"data.root={synth_crops}", "trainer.max_steps=2",
                                   *TINY], out))
    return out / "checkpoints" / "last.ckpt"


def test_eval_scores_the_split_it_names(tmp_path, pose_ckpt):
    on_train = evaluate(compose_config("eval", [f"ckpt_path={pose_ckpt}", "split=train"], tmp_path / "train"))
    on_test = evaluate(compose_config("eval", [f"ckpt_path={pose_ckpt}", "split=test"], tmp_path / "test"))
    assert set(on_train["metrics"]) == {"train", "train/mean_pose"}
    assert on_train["summary"]["dataset_split"] == "train" and "train" in on_train["curves"]
    assert on_train["metrics"]["train"] != on_test["metrics"]["test"]
    with pytest.raises(ValueError, match="split 'trian' is not in"):
        evaluate(compose_config("eval", [f"ckpt_path={pose_ckpt}", "split=trian"], tmp_path / "typo"))


def test_a_protocol_of_another_task_is_refused(tmp_path, pose_ckpt):
    for protocol in ("egohands", "oxford"):
        with pytest.raises(ValueError, match="is a detection protocol"):
            evaluate(compose_config("eval", [f"ckpt_path={pose_ckpt}", f"protocol={protocol}"], tmp_path / protocol))
    with pytest.raises(ValueError, match="small_hand_area"):
        evaluate(compose_config("eval", [f"ckpt_path={pose_ckpt}", "protocol.small_hand_area=10"], tmp_path / "key"))


def test_overridden_protocol_keys_are_part_of_the_name(tmp_path, pose_ckpt):
    named = evaluate(compose_config("eval", [f"ckpt_path={pose_ckpt}", "protocol=rhd"], tmp_path / "rhd"))
    assert named["protocol"]["name"] == "rhd_hand3d"
    changed = evaluate(compose_config("eval", [f"ckpt_path={pose_ckpt}", "protocol=rhd", "protocol.alignment=procrustes"],
                                      tmp_path / "rhd_procrustes"))
    assert changed["protocol"]["name"] == "rhd_hand3d [alignment=procrustes]"
    assert changed["protocol"]["alignment"] == "procrustes"
    run_own = evaluate(compose_config("eval", [f"ckpt_path={pose_ckpt}", "protocol.alignment=procrustes"], tmp_path / "own"))
    assert run_own["protocol"]["name"] == "handkit_root_scale [alignment=procrustes]"


# ------------------------------------------------------------------ the run folder and a missing checkpoint
def test_eval_runs_are_named_after_what_they_score_and_need_a_checkpoint(tmp_path):
    from omegaconf import OmegaConf

    from handkit.config import compose_config as library_compose
    from handkit.config import eval_run_name

    assert eval_run_name("runs/train/2026-01-01_pose3d_full/checkpoints/last.ckpt", None) == \
        "2026-01-01_pose3d_full_last"
    assert eval_run_name(None, "mediapipe") == "backend_mediapipe" and eval_run_name(None, None) == "eval"
    cfg = library_compose("eval", ["ckpt_path=runs/train/r1/checkpoints/epoch003.ckpt"])
    assert OmegaConf.select(cfg, "experiment_name") == "r1_epoch003"
    with pytest.raises(ValueError, match=r"handkit-eval needs ckpt_path=<runs/\.\.\./checkpoints/last\.ckpt>"):
        evaluate(compose_config("eval", [], tmp_path / "eval"))
    assert not (tmp_path / "eval").exists()  # refused before the run folder is claimed
