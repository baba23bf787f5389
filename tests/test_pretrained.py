"""The shipped pretrained models: sha256-checked lookup, the model card writer, the config default."""

from __future__ import annotations

import json

import pytest

from handkit import pretrained
from handkit.pretrained import card


@pytest.fixture
def shipped(tmp_path, monkeypatch):
    """A pretrained folder with one exported detector and its training run's metrics.json."""
    monkeypatch.setattr(pretrained, "PRETRAINED_DIR", tmp_path)
    monkeypatch.setattr(card, "PRETRAINED_DIR", tmp_path)
    pretrained._index.cache_clear()
    (tmp_path / "hand_detector.onnx").write_bytes(b"not really onnx, but bytes with a digest")
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps({
        "task": "DetectionTask",
        "metrics": {"test": {"hand_ap": 0.61, "hand_ap50": 0.96, "left_ap50": 0.9, "right_ap50": 0.92}},
        "protocol": {"name": "detection_coco"},
        "reproducibility": {"seed": 0, "torch_threads": 1, "versions": {"torch": "x"}},
        "summary": {"data": {"input_size": 256, "batch_size": 16,
                             "synth": {"kind": "scenes", "renderer": "mesh", "n": 4000, "image_size": 256, "seed": 0}},
                    "model": {"name": "centernet", "width": 0.25}, "parameters": 1.2e6, "global_step": 2500,
                    "epochs": 10, "fit_seconds": 4800.0},
    }))
    yield tmp_path
    pretrained._index.cache_clear()


def test_card_and_index_then_a_checked_lookup(shipped):
    path = card.write_card("detector", shipped / "run", "handkit-train experiment=det_centernet preset=cpu_converge")
    text = path.read_text()
    digest = pretrained.sha256_file(shipped / "hand_detector.onnx")
    assert digest in text and "preset=cpu_converge" in text and "renderer `mesh`" in text
    assert "| `hand_ap50` | AP@.50, both sides as one class | 0.96 |" in text
    index = json.loads((shipped / "index.json").read_text())
    assert index["hand_detector.onnx"]["sha256"] == digest
    pretrained._index.cache_clear()
    assert pretrained.pretrained_path("detector") == str(shipped / "hand_detector.onnx")
    pretrained.check_if_pretrained(shipped / "hand_detector.onnx")


def test_a_changed_file_is_refused(shipped):
    card.write_card("detector", shipped / "run", "cmd")
    pretrained._index.cache_clear()
    (shipped / "hand_detector.onnx").write_bytes(b"tampered")
    with pytest.raises(ValueError, match="sha256"):
        pretrained.pretrained_path("detector")
    with pytest.raises(ValueError, match="sha256"):
        pretrained.check_if_pretrained(shipped / "hand_detector.onnx")


def test_missing_model_names_the_rebuild_command(shipped):
    with pytest.raises(FileNotFoundError, match="make pretrained"):
        pretrained.pretrained_path("pose")
    with pytest.raises(ValueError, match="role"):
        pretrained.pretrained_path("segmenter")
    pretrained.check_if_pretrained(shipped / "run" / "metrics.json")  # not a shipped model: nothing to check


def test_every_shipped_model_matches_its_index():
    """The models committed in handkit/pretrained/ are the ones their cards and index describe."""
    pretrained._index.cache_clear()
    index = pretrained._index()
    assert set(index) <= {f"{stem}.onnx" for stem in pretrained.MODELS.values()}
    for name, entry in index.items():
        role = entry["role"]
        assert pretrained.pretrained_path(role).endswith(name)
        assert entry["sha256"] in (pretrained.PRETRAINED_DIR / entry["card"]).read_text()
    total = sum((pretrained.PRETRAINED_DIR / n).stat().st_size for n in index)
    assert total <= 25e6
