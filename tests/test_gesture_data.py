"""Gesture data: the synthetic gesture kind, class sets, the GestureDataModule's items and subject
splits, and a short training of HandClasNet on generated gesture crops that beats chance on
held-out data."""

from __future__ import annotations

import json
from collections import Counter

import cv2
import numpy as np
import pytest
import torch

from handkit.data.gesture_datamodule import GestureDataModule
from handkit.data.synth import generate_dataset
from handkit.hand.gestures import CLASS_SETS, GESTURE_NAMES, PAPER_B_GESTURES, class_set
from handkit.losses import gesture_classification_loss
from handkit.models import create_model
from handkit.tasks.gesture import score_gestures


@pytest.fixture(scope="module")
def gesture_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("gestures") / "synth_gestures"
    generate_dataset(root, 720, seed=3, kind="gestures", image_size=64, max_tilt_deg=30, progress=False)
    return root


def test_synthetic_gesture_kind_takes_the_presets_in_turn(gesture_root):
    from handkit.data.schema import read_dataset

    ds = read_dataset(gesture_root)
    labels = ds.samples.column("gesture").to_pylist()
    assert labels[:12] == list(GESTURE_NAMES)
    assert set(Counter(labels).values()) == {60}
    assert ds.instances.column("gesture").to_pylist() == labels  # one hand per crop, same label
    assert ds.manifest["generator"]["kind"] == "gestures"


def test_class_sets():
    assert len(class_set("fingerspelling24").labels) == 24 and "j" not in class_set("fingerspelling24").labels
    assert len(class_set("paper_b33").labels) == 33
    assert class_set("table2").labels == PAPER_B_GESTURES == ("5", "C", "7", "F", "O", "R", "D")
    assert set(CLASS_SETS) == {"synth_presets", "table2", "fingerspelling24", "paper_b33"}
    with pytest.raises(ValueError, match="unknown class set 'asl'"):
        class_set("asl")


def test_datamodule_items_and_class_subset(gesture_root):
    dm = GestureDataModule(str(gesture_root), classes="table2", batch_size=8, input_size=48, augment=None)
    dm.setup("fit")
    tr = dm.datasets["train"]
    assert set(tr.labels) == set(range(7))  # only the seven Table II gestures
    assert sum(tr.skipped.values()) > 0 and set(tr.skipped) == set(GESTURE_NAMES) - set(PAPER_B_GESTURES)
    item = tr[0]
    assert item["rgb"].shape == (3, 48, 48) and item["depth"].shape == (1, 48, 48) and item["has_depth"]
    assert -1.0 <= item["depth"].min() and item["depth"].max() <= 1.0 and (item["depth"] < 1).mean() > 0.2
    batch = next(iter(dm.train_dataloader()))
    assert batch["label"].dtype == torch.int64 and batch["rgb"].shape == (8, 3, 48, 48)


def test_vocabulary_mismatch_is_an_error_naming_the_dataset(gesture_root):
    dm = GestureDataModule(str(gesture_root), classes="fingerspelling24", batch_size=8, input_size=48)
    with pytest.raises(ValueError, match="gesture vocabulary .*synth_asl_approx.* choose data.classes"):
        dm.setup("fit")


def _fingerspelling_like(root, subjects=("A", "B", "C"), letters=("a", "b"), per=3, size=40):
    """A tiny folder in the unified format with image-level labels and no boxes, by subject
    (what the fingerspelling5 converter writes), built through the converter on its raw layout."""
    from data_tools.convert import create_converter, run_conversion

    raw = root / "raw" / "dataset5"
    for s in subjects:
        for letter in letters:
            d = raw / s / letter
            d.mkdir(parents=True)
            for k in range(per):
                cv2.imwrite(str(d / f"color_0_{k:04d}.png"), np.full((size, size, 3), 40 * k, np.uint8))
                depth = np.full((size, size), 1500, np.uint16)
                depth[8:32, 8:32] = 700
                cv2.imwrite(str(d / f"depth_0_{k:04d}.png"), depth)
    out = root / "converted"
    run_conversion(create_converter("fingerspelling5"), raw.parent, out, progress=False)
    return out


def test_leave_one_subject_out_split_over_converted_fingerspelling5(tmp_path):
    root = _fingerspelling_like(tmp_path)
    dm = GestureDataModule(str(root), classes="fingerspelling24", batch_size=4, input_size=32, augment=None,
                           subject_split={"test": ["B"], "val": ["C"]})
    dm.setup(None)
    subjects = {name: {dm.datasets[name].subjects[r] for r in dm.datasets[name].rows} for name in dm.datasets}
    assert subjects == {"train": {"A"}, "val": {"C"}, "test": {"B"}}
    item = dm.datasets["test"][0]
    assert item["has_depth"] and item["depth"].shape == (1, 32, 32)
    # the whole image is the box (no instances): the wall at 1.5 m lies outside the gate around 0.7 m
    assert item["depth"][0, 0, 0] == 1.0 and item["depth"][0, 16, 16] == 0.0
    assert (item["rgb"][:, 0, 0] == item["rgb"][:, 1, 1]).all()
    # held-out validation frames from the training subjects when val is null: deterministic
    dm2 = GestureDataModule(str(root), classes="fingerspelling24", batch_size=4, input_size=32, augment=None,
                            subject_split={"test": ["A"], "val": None}, val_fraction=0.5)
    dm2.setup(None)
    assert {dm2.datasets["test"].subjects[r] for r in dm2.datasets["test"].rows} == {"A"}
    assert len(dm2.datasets["val"]) + len(dm2.datasets["train"]) == 12
    with pytest.raises(ValueError, match=r"subject_split.test names subjects \['Q'\]"):
        GestureDataModule(str(root), classes="fingerspelling24", input_size=32,
                          subject_split={"test": ["Q"]}).setup("fit")
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["gesture_vocab"]["asl_fingerspelling_24"][:2] == ["a", "b"]


def _evaluate(model, loader):
    model.eval()
    outs = {"fused": [], "rgb": [], "depth": []}
    labels = []
    with torch.no_grad():
        for batch in loader:
            out = model({s: batch[s] for s in model.streams})
            outs["fused"].append(out["log_prob"])
            for s, z in out["logits"].items():
                outs[s].append(z)
            labels.append(batch["label"])
    y = torch.cat(labels)
    return {k: score_gestures(torch.cat(v), y, model.num_classes)["accuracy"] for k, v in outs.items() if v}


@pytest.mark.slow  # a minute or more of training: .ci/run runs it (-m slow)
def test_handclasnet_learns_generated_gestures_and_fusion_helps(gesture_root):
    """A few hundred steps on the twelve synthetic presets: each stream and the fused output beat
    chance (1/12) by a wide margin (3x) on held-out crops, and the fusion beats the weaker stream.
    This short a run leaves one stream overconfident, so the product can trail the better stream
    here; that the fusion beats both is the slow test on the CPU preset's schedule
    (``test_cpu_preset_fusion_beats_both_streams``)."""
    torch.manual_seed(0)
    np.random.seed(0)
    dm = GestureDataModule(str(gesture_root), classes="synth_presets", batch_size=32, input_size=48, cache_images=True,
                           augment={"hflip": 0.5, "scale": 0.1, "shift": 0.05, "color_jitter": 0.5, "noise": 0.0,
                                    "blur": 0.0})
    dm.setup("fit")
    model = create_model("handclasnet", num_classes=12, streams=("rgb", "depth"), backbone="tinynet_e", input_size=48,
                         drop_rate=0.0)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    step = 0
    while step < 240:
        for batch in dm.train_dataloader():
            model.train()
            loss = gesture_classification_loss(model({s: batch[s] for s in model.streams}), batch["label"])["loss"]
            opt.zero_grad()
            loss.backward()
            opt.step()
            step += 1
            if step == 240:
                break
    acc = _evaluate(model, dm.val_dataloader())
    n_val = len(dm.datasets["val"])
    assert n_val >= 60
    for name, a in acc.items():
        assert a > 3 / 12, f"{name} accuracy {a:.2f} is not well above chance 0.08 ({acc})"
    assert acc["fused"] > min(acc["rgb"], acc["depth"]), acc


@pytest.mark.slow
def test_cpu_preset_fusion_beats_both_streams(tmp_path):
    """The done-when of the fusion on the CPU preset's full schedule (about 4 minutes on 2 cores):
    HandClasNet's fused test accuracy is at least that of each of its two streams (each stream is
    trained on its own loss, so each is what the single-stream model of the same recipe learns)."""
    from handkit.cli.train import train
    from tests.conftest import compose_config

    cfg = compose_config("train", ["experiment=cls_handclasnet", "preset=cpu", "logger=csv"], output_dir=tmp_path)
    m = train(cfg)["metrics"]["test"]
    assert m["accuracy_rgb"] > 3 / 12 and m["accuracy_depth"] > 3 / 12
    assert m["accuracy"] >= max(m["accuracy_rgb"], m["accuracy_depth"]), m
