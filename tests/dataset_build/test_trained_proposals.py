"""Both builders with proposals from a briefly trained handkit detector: DuHandLocNet on HSV-fused
RGB-D (fusion3, the 3MHand input of paper B) trained 150 steps on synthetic scenes, its checkpoint
given to ``handkit-data build-3mhand`` / ``build-dualhands --backend handkit --detector`` without a
pose network (boxes, sides from its body constraint, scores). The datasets validate and the
proposals find the session's hands, with their sides."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from data_tools.cli import main as data_main
from data_tools.fixtures.session import write_session
from handkit.cli.train import train
from handkit.data.schema import read_dataset
from handkit.data.validate import validate_dataset
from tests.conftest import compose_config

# a 150-step detector training: outside the default suite's budget; .ci/run runs it (-m slow)
pytestmark = pytest.mark.slow

STEPS = 150
SIZE = 128


@pytest.fixture(scope="module")
def fused_detector(tmp_path_factory) -> Path:
    from handkit.data.synth import generate_dataset

    root = tmp_path_factory.mktemp("trained")
    scenes = generate_dataset(root / "scenes", n=200, seed=21, kind="scenes", image_size=SIZE, progress=False)
    over = ["experiment=det_duhandlocnet", "fusion=fusion3", "preset=cpu", f"data.root={scenes}",
            f"trainer.max_steps={STEPS}", f"trainer.val_check_interval={STEPS}", "trainer.log_every_n_steps=50",
            f"task.optimizer.milestones=[{STEPS - 30}]", "logger=csv", "~callbacks.progress"]
    train(compose_config("train", over, root / "run"))
    ckpt = root / "run" / "checkpoints" / "last.ckpt"
    assert ckpt.is_file()
    return ckpt


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def _matched(out: Path, session: Path, kind: str) -> tuple[int, int, int]:
    """(true hands, proposals over IoU 0.5 with a true hand, those of the true hand's side)."""
    frames = {f"{kind}/{session.name}/{fr['index']:06d}": fr["hands"]
              for fr in json.loads((session / "truth.json").read_text())["frames"]}
    inst = read_dataset(out).instances.to_pylist()
    hit = sided = 0
    for r in inst:
        ious = [(_iou(r["bbox_xyxy"], h["box"]), h["side"]) for h in frames[r["sample_id"]]]
        best, side = max(ious)
        hit += best >= 0.5
        sided += best >= 0.5 and side == r["hand_side"]
    return sum(len(h) for h in frames.values()), hit, sided


@pytest.mark.parametrize("kind", ["3mhand", "dualhands"])
def test_builders_with_a_trained_detector(fused_detector, tmp_path, kind):
    session = write_session(tmp_path / "sessions" / f"{kind}_s01", 12, kind=kind, image_size=SIZE,
                            frames_per_range=4, seed=7)
    out = tmp_path / kind
    args = [f"build-{kind}", str(session), "--out", str(out), "--backend", "handkit", "--detector", str(fused_detector)]
    if kind == "3mhand":
        args += ["--classes", "synth_presets"]
    assert data_main(args) == 0
    assert validate_dataset(out) == []
    ds = read_dataset(out)
    inst = ds.instances.to_pylist()
    assert {r["proposal_source"] for r in inst} == {f"handkit:{fused_detector.name}"}
    assert all(0.0 < r["score"] <= 1.0 and r["review_state"] == "proposed" for r in inst)
    assert all(r["kp2d"] is None for r in inst)  # no pose network: boxes, sides and scores only
    total, hit, sided = _matched(out, session, kind)
    print(f"{kind}: {len(inst)} proposals, {hit} of {total} true hands found (IoU >= 0.5), {sided} with their side")
    # sides from the body constraint of a 150-step detector: well above chance (0.5), not perfect
    assert hit >= 0.5 * total and sided >= 0.75 * hit
