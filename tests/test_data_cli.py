"""handkit-data subcommands on the tiny dataset of test_validate."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from data_tools import cli
from data_tools.cli import main
from data_tools.preview import colorbar_width
from data_tools.stats import dataset_stats
from handkit import viz
from handkit.data.validate import validate_dataset
from tests.test_validate import make_records, write_dataset


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    return write_dataset(tmp_path / "tiny", *make_records())


def test_validate_ok(tiny: Path, capsys):
    assert main(["validate", str(tiny)]) == 0
    assert "OK" in capsys.readouterr().out


def test_validate_reports_sample_and_column(tmp_path: Path, capsys):
    samples, instances, bodies = make_records()
    instances[5]["kp2d"][2] += [3.0, 3.0]
    root = write_dataset(tmp_path / "bad", samples, instances, bodies)
    (root / "mask" / "000001.png").unlink()
    assert main(["validate", str(root)]) == 1
    out = capsys.readouterr().out
    assert "instances[sample=tiny/000002, instance=1].kp2d: reprojection error" in out
    assert "samples[sample=tiny/000001].mask_path: file not found" in out
    assert "2 violations" in out
    assert main(["validate", str(root), "--no-files", "--tol", "10"]) == 0


def test_validate_caps_the_printed_list(tmp_path: Path, capsys, monkeypatch):
    monkeypatch.setattr(cli, "MAX_PRINTED_VIOLATIONS", 3)
    samples, instances, bodies = make_records()
    for inst in instances:
        inst["hand_side"] = "both"
    assert main(["validate", str(write_dataset(tmp_path / "bad", samples, instances, bodies))]) == 1
    out = capsys.readouterr().out
    assert out.count("hand_side") == 3
    assert f"{len(instances)} violations in {tmp_path / 'bad'} ({len(instances) - 3} not shown)" in out


def test_stats(tiny: Path, capsys):
    stats = dataset_stats(tiny)
    assert stats["samples_per_split"] == {"train": 3, "val": 1}
    assert stats["hands_per_split_side"] == {
        "train": {"left": 3, "right": 3, "unknown": 0},
        "val": {"left": 1, "right": 1, "unknown": 1},
    }
    assert stats["gestures"]["sample"] == {"fist": 2, "open": 2}
    assert stats["keypoints"]["kp2d"]["fraction"] == pytest.approx(8 / 9)
    assert stats["keypoints"]["kp2d"]["mean_annotated_joints"] == pytest.approx((21 + 15) / 2)
    assert stats["availability"] == {"depth": 1.0, "mask": 1.0, "K": 1.0}
    assert main(["stats", str(tiny)]) == 0
    out = capsys.readouterr().out
    assert "4 samples, 9 hands, 4 bodies" in out
    assert "train" in out and "val" in out
    assert main(["stats", str(tiny), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["num_instances"] == 9


@pytest.mark.parametrize("depth", [False, True])
def test_preview_writes_grid(tiny: Path, tmp_path: Path, depth: bool):
    out = tmp_path / "grid.png"
    args = ["preview", str(tiny), "--out", str(out), "--n", "3", "--cols", "2", "--size", "64"]
    assert main(args + (["--depth"] if depth else [])) == 0
    img = cv2.imread(str(out))
    tile_width = 64 + (64 + colorbar_width(64) if depth else 0)  # image, depth, the depth's colour bar
    assert img.shape == (2 * 64, 2 * tile_width, 3)
    assert (img != 0).any()


def test_preview_split_and_missing_dataset(tiny: Path, tmp_path: Path, capsys):
    out = tmp_path / "val.png"
    assert main(["preview", str(tiny), "--out", str(out), "--split", "val", "--size", "32"]) == 0
    assert cv2.imread(str(out)).shape == (32, 32, 3)
    assert main(["preview", str(tiny), "--out", str(out), "--split", "nope"]) == 2
    assert main(["stats", str(tmp_path / "absent")]) == 2
    assert "error" in capsys.readouterr().out


def test_draw_hand_colours_fingers():
    img = np.zeros((64, 64, 3), np.uint8)
    kp = np.stack([np.linspace(5, 60, 21), np.full(21, 32.0)], axis=1)
    state = np.full(21, 2)
    state[17:] = 0
    viz.draw_hand(img, kp, state, thickness=1, radius=1)
    colours = {tuple(int(c) for c in px) for px in img.reshape(-1, 3)}
    assert viz.FINGER_COLORS["thumb"] in colours
    assert viz.FINGER_COLORS["little"] not in colours


@pytest.mark.parametrize("kind", ["crops", "scenes"])
def test_synth_dataset_validates(tmp_path: Path, kind: str):
    out = tmp_path / "synth"
    assert main(["synth", "--out", str(out), "--n", "8", "--seed", "0", "--kind", kind, "--size", "64"]) == 0
    assert [str(v) for v in validate_dataset(out)] == []
