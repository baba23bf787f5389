"""Detection runs end to end on a tiny scenes set: train (a few steps) -> eval with the Egohands /
Oxford protocols -> the detection, left/right and fusion tables."""

import numpy as np
import pytest

from handkit.cli.eval import evaluate
from handkit.cli.report import main as report_main
from handkit.cli.train import train
from handkit.data.schema import read_dataset
from handkit.metrics.record import read_metrics
from tests.conftest import compose_config

TINY = [
    "preset=cpu",
    "data.input_size=64",
    "data.batch_size=4",
    "model.head_channels=8",
    "logger=csv",
    "trainer.max_steps=3",
    "trainer.val_check_interval=3",
    "~callbacks.progress",
]


@pytest.fixture(scope="module")
def fusion_runs(synth_scenes, tmp_path_factory):
    """Two det_fusion runs (rgb, fusion3) and one DuHandLocNet run."""
    root = tmp_path_factory.mktemp("det_runs")
    runs = {}
    for name, overrides in {
        "rgb": ["experiment=det_fusion", "fusion=rgb"],
        "fusion3": ["experiment=det_fusion", "fusion=fusion3"],
        "duhandlocnet": ["experiment=det_duhandlocnet"],
    }.items():
        train(compose_config("train", [*overrides, f"data.root={synth_scenes}", *TINY], root / name))
        runs[name] = root / name
    return runs


def test_run_record_holds_detection_metrics_speed_and_figure(fusion_runs):
    rec = read_metrics(fusion_runs["fusion3"])
    assert rec["task"] == "DetectionTask" and rec["experiment"] == "det_fusion"
    assert rec["summary"]["data"]["fusion"] == "fusion3" and rec["protocol"]["protocol"] == "coco"
    for stage in ("val", "test"):
        m = rec["metrics"][stage]
        assert 0.0 <= m["hand_ap"] <= m["hand_ap50"] <= 1.0 and m["num_gt"] > 0
    assert rec["speed"]["fps_batch1"] > 0 and rec["speed"]["input_size"] == 64
    assert (fusion_runs["fusion3"] / "detections_test.png").is_file()


@pytest.mark.parametrize("protocol, name", [("egohands", "egohands_coco"), ("oxford", "oxford_hands")])
def test_eval_with_detection_protocols(fusion_runs, synth_scenes, tmp_path, protocol, name):
    ckpt = fusion_runs["rgb"] / "checkpoints" / "last.ckpt"
    # the 128 px synthetic hands span about 60-1300 px^2: the Oxford rule scaled to 500 px^2
    extra = ["protocol.small_hand_area=500", "split=val"] if protocol == "oxford" else ["split=val"]
    rec = evaluate(compose_config("eval", [f"ckpt_path={ckpt}", f"protocol={protocol}", *extra], tmp_path))
    # handkit-eval records keys set beside a named protocol in its name (oxford: small_hand_area=500)
    assert rec["protocol"]["name"].startswith(name) and rec["protocol"]["protocol"] == ("oxford" if protocol == "oxford" else "coco")
    assert ("small_hand_area=500" in rec["protocol"]["name"]) == (protocol == "oxford")
    m = read_metrics(tmp_path)["metrics"]["val"]
    boxes = read_dataset(synth_scenes).array("instances", "bbox_xyxy")
    split = read_dataset(synth_scenes).samples.to_pandas().set_index("sample_id")["split"]
    in_val = split.loc[read_dataset(synth_scenes).instances.column("sample_id").to_pylist()].to_numpy() == "val"
    areas = np.prod(boxes[in_val, 2:] - boxes[in_val, :2], axis=1)
    assert m["num_gt"] == in_val.sum()
    assert m["num_gt_ignored"] == ((areas <= 500).sum() if protocol == "oxford" else 0)
    assert 0.0 <= m.get("hand_ap50", 0.0) <= 1.0  # absent (NaN) when every hand is ignored


def test_reports_build_the_detection_tables(fusion_runs, tmp_path):
    out = tmp_path / "reports"
    runs = [str(p) for p in fusion_runs.values()]
    assert report_main(["detection", *runs, "--out", str(out)]) == 0
    md = (out / "detection.md").read_text()
    assert "HandDetNet" in md and "DuHandLocNet" in md and "0.798" in md  # paper row beside ours
    assert "paper: Egohands AP@[.50:.95]" in md and "ours: AP@[.50:.95] (test split)" in md
    assert "row order by our AP@[.50:.95] vs the paper's Egohands AP@[.50:.95]" in md and 'top_k=100' in md
    assert (out / "detection_examples.png").is_file()
    assert report_main(["detection_sides", str(fusion_runs["duhandlocnet"]), "--out", str(out)]) == 0
    assert "0.984" in (out / "detection_sides.md").read_text()
    assert report_main(["fusion", str(fusion_runs["fusion3"]), str(fusion_runs["rgb"]), "--out", str(out)]) == 0
    fusion = (out / "fusion.md").read_text()
    assert "0.745" in fusion and fusion.index("| RGB ") < fusion.index("| Fusion 3 (HSV, V = D)")  # paper order
    assert "paper B Table V: AP@[.50:.95] (3MHand)" in fusion and "row order by our AP@[.50:.95]" in fusion
    # all three runs given: the DuHandLocNet run is no fusion run, skipped and counted
    assert report_main(["fusion", *runs, "--out", str(out)]) == 0
    assert "skipped 1 of 3 metrics file(s)" in (out / "fusion.md").read_text()
