"""The train -> resume -> eval -> report path on a tiny synthetic set (a few steps each)."""

import json

from handkit.cli.eval import evaluate
from handkit.cli.report import main as report_main
from handkit.cli.train import train
from handkit.metrics.record import read_metrics
from tests.conftest import compose_config

TINY = [
    "preset=cpu",
    "data.input_size=32",
    "data.batch_size=4",
    "model.channels=8",
    "model.part_channels=8",
    "model.fc_hidden=16",
    "model.hourglass_depth=2",
    "logger=csv",
    "trainer.val_check_interval=2",
    "~callbacks.progress",
]


def test_train_resume_eval_report(tmp_path, synth_crops):
    runs = {}
    for exp in ["pose3d_baseline", "pose3d_full"]:
        out = tmp_path / exp
        cfg = compose_config("train", [f"experiment={exp}", f"data.root={synth_crops}", "trainer.max_steps=4", *TINY], out)
        rec = train(cfg)
        runs[exp] = out
        saved = read_metrics(out)
        assert saved["experiment"] == exp and saved["summary"]["global_step"] == 4
        for stage in ("val", "test", "test/mean_pose"):
            m = saved["metrics"][stage]
            assert 0.0 <= m["auc_20_50"] <= 1.0 and m["mean_epe_mm"] > 0
        for stage in ("val", "test"):  # the heatmaps' 2D joints, in image px, beside the 3D metrics
            m = saved["metrics"][stage]
            assert 0.0 <= m["pck2d@0.2_bbox"] <= 1.0 and 0.0 <= m["auc2d_0_30px"] <= 1.0 and m["epe2d_px"] > 0
            assert "heatmap_peak" in m
        assert "epe2d_px" not in saved["metrics"]["test/mean_pose"]
        assert len(saved["curves"]["test"]["pck_curve"]) == len(saved["curves"]["test"]["thresholds_mm"])
        assert (out / "config.yaml").is_file() and (out / "checkpoints" / "last.ckpt").is_file()
        assert (out / "csv" / "metrics.csv").is_file()
        assert rec["metrics"] == saved["metrics"]

    # resume: two more steps from the last checkpoint
    out = tmp_path / "resumed"
    ckpt = runs["pose3d_full"] / "checkpoints" / "last.ckpt"
    cfg = compose_config(
        "train",
        ["experiment=pose3d_full", f"data.root={synth_crops}", "trainer.max_steps=6", f"ckpt_path={ckpt}", *TINY],
        out,
    )
    assert train(cfg)["summary"]["global_step"] == 6

    # evaluation of a checkpoint writes the same metrics file
    out = tmp_path / "eval"
    cfg = compose_config("eval", [f"ckpt_path={ckpt}", "split=val"], out)
    rec = evaluate(cfg)
    assert read_metrics(out)["metrics"]["val"]["auc_20_50"] == rec["metrics"]["val"]["auc_20_50"]
    assert read_metrics(out)["metrics"]["val"]["epe2d_px"] == rec["metrics"]["val"]["epe2d_px"] > 0
    assert rec["protocol"]["alignment"] == "root_scale"
    # another protocol on the test split: recorded in the file, and Procrustes never scores worse EPE
    plain = evaluate(compose_config("eval", [f"ckpt_path={ckpt}"], tmp_path / "eval_test"))
    out = tmp_path / "eval_procrustes"
    aligned = evaluate(compose_config("eval", [f"ckpt_path={ckpt}", "protocol.alignment=procrustes"], out))
    assert read_metrics(out)["protocol"]["alignment"] == "procrustes"
    assert aligned["metrics"]["test"]["mean_epe_mm"] < plain["metrics"]["test"]["mean_epe_mm"]

    # fingertip protocol on a converted EgoDexter fixture (5 annotated 3D joints per hand)
    from data_tools.convert import create_converter, run_conversion
    from tests.convert.test_egodexter import make_egodexter

    ed = tmp_path / "ed_unified"
    run_conversion(create_converter("egodexter"), make_egodexter(tmp_path / "EgoDexter"), ed, progress=False)
    out = tmp_path / "eval_ed"
    over = [f"ckpt_path={ckpt}", "protocol=do_ed", "data=pose3d_folder", f"data.root={ed}", "data.min_kp3d=1",
            "data.input_size=32"]
    rec = evaluate(compose_config("eval", over, out))
    assert rec["protocol"]["name"] == "do_ed_fingertips" and rec["protocol"]["keypoints"] == [4, 8, 12, 16, 20]
    assert 0.0 <= rec["metrics"]["test"]["auc_20_50"] <= 1.0 and "test/mean_pose" in rec["metrics"]

    # comparison table over the two runs
    rep = tmp_path / "reports"
    assert report_main(["ablation", str(runs["pose3d_baseline"]), str(runs["pose3d_full"]), "--out", str(rep)]) == 0
    md = (rep / "pose3d_ablation.md").read_text()
    assert "0.893" in md and "0.955" in md and "mean pose" in md
    assert (rep / "pose3d_ablation.png").stat().st_size > 1000
    stamp, table = (rep / "pose3d_ablation.tex").read_text().split("\n", 1)
    assert stamp.startswith("% _Produced by `") and table.startswith("\\begin{table}")  # the stamp as a comment
    rows = (rep / "pose3d_ablation.csv").read_text().splitlines()
    assert len(rows) == 1 + 3  # header, two runs, mean pose
    assert "ours: AUC 20-50mm (test split)" in rows[0] and "paper A Fig. 9: 3D PCK (FreiHAND" in rows[0]
    assert "row order by our AUC 20-50mm vs the paper's Fig. 9 3D PCK" in md and 'alignment="root_scale"' in md
    # the checkpoint re-scored with one protocol key overridden: refused beside the run (the alignment differs,
    # whatever the protocol's name says)
    over = ["ablation", str(runs["pose3d_full"]), str(tmp_path / "eval_procrustes"), "--out", str(tmp_path / "rep2")]
    assert report_main(over) == 2 and not (tmp_path / "rep2").exists()
    # the same protocol re-scored on the test split shares a table with the run
    assert report_main(["ablation", str(runs["pose3d_full"]), str(tmp_path / "eval_test"), "--out", str(tmp_path / "rep3")]) == 0
    json.dumps(rec)
