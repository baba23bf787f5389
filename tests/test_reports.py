"""Report builders and ``handkit-report`` on hand-built metrics files (no training): protocol
identity, honest column names and the ordering line, named errors, the output guard, task selection."""

from __future__ import annotations

import copy
import inspect
import json
import signal

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml
from scipy import stats

from handkit.cli.report import main as report_main
from handkit.metrics.record import read_metrics, write_metrics
from handkit.outputs import LEDGER, OutputError
from handkit.reports.detection import detection_sides_table, detection_table, fusion_table
from handkit.reports.registry import REPORTS, report_builder
from handkit.reports.tables import collect_runs, common_protocol, ordering_note, pose3d_ablation

#: conf/protocol/rhd.yaml resolved over conf/task/pose3d.yaml's metric, as run_record stores it
POSE_PROTOCOL = {
    "name": "rhd_hand3d", "alignment": "root_scale", "root_joint": "wrist", "scale_bone": "middle_mcp_pip",
    "palm_root": True, "keypoints": None, "curve_mm": [0.0, 50.0, 20], "auc_mm": [[0.0, 50.0, 20], [20.0, 50.0, 15]],
    "min_valid_points": 1,
}
#: conf/task/detection.yaml's metric
DET_PROTOCOL = {"name": "detection_coco", "protocol": "coco", "small_hand_area": 1500.0, "top_k": 100,
                "figure_score": 0.3}
POSE_EXPERIMENTS = {"pose3d_baseline": (False, False), "pose3d_cascade": (True, False), "pose3d_bone": (False, True),
                    "pose3d_full": (True, True)}


def pose_record(exp: str, auc: float, protocol: dict | None = None) -> dict:
    cascade, bone = POSE_EXPERIMENTS.get(exp, (False, False))
    stage = {"auc_20_50": auc, "pck@20": auc - 0.2, "mean_epe_mm": 40.0 - 10 * auc, "median_epe_mm": 35.0}
    return {
        "task": "Pose3DTask", "experiment": exp, "dataset": "/data/synth_crops",
        "protocol": copy.deepcopy(protocol or POSE_PROTOCOL),
        "metrics": {"test": stage, "val": stage, "test/mean_pose": {"auc_20_50": 0.1, "pck@20": 0.05}},
        "curves": {"test": {"thresholds_mm": [0.0, 25.0, 50.0], "pck_curve": [0.0, auc / 2, auc]}},
        "summary": {"global_step": 4, "parameters": 2_000_000, "model": {"name": "pose3dnet", "cascade": cascade},
                    "loss": {"use_bone_loss": bone}},
    }


def det_record(exp: str, ap: float, model: str = "handdetnet", fusion: str = "rgb", protocol: dict | None = None,
               classes: str = "hand") -> dict:
    stage = {"hand_ap": ap, "hand_ap50": min(1.0, ap + 0.2), "hand_ap75": ap - 0.1, "hand_voc_ap50": ap + 0.15,
             "left_ap50": ap + 0.1, "right_ap50": ap + 0.05, "left_ap": ap, "right_ap": ap - 0.02, "num_gt": 10.0}
    return {
        "task": "DetectionTask", "experiment": exp, "dataset": "/data/synth_scenes",
        "protocol": copy.deepcopy(protocol or DET_PROTOCOL), "metrics": {"test": stage, "val": stage},
        "speed": {"fps_batch1": 20.0, "threads": 2},
        "summary": {"global_step": 3, "parameters": 5_000_000, "model": {"name": model},
                    "data": {"fusion": fusion, "classes": classes, "d_min": 300.0, "d_max": 1500.0}},
    }


def write_runs(root, records: dict[str, dict]):
    return {name: write_metrics(root / name, rec).parent for name, rec in records.items()}


def ablation_runs(root, aucs=(0.5, 0.7, 0.6, 0.8)):
    return write_runs(root, {exp: pose_record(exp, auc) for exp, auc in zip(POSE_EXPERIMENTS, aucs)})


def table_notes(md_path) -> list[str]:
    return [line[2:] for line in md_path.read_text().splitlines() if line.startswith("- ")]


# 1. protocol identity ---------------------------------------------------------------------------


def test_ablation_refuses_a_run_with_one_protocol_key_overridden(tmp_path, capsys):
    runs = ablation_runs(tmp_path / "runs")
    # handkit-eval ... protocol=rhd protocol.alignment=procrustes: same name, another alignment
    over = write_runs(tmp_path / "runs", {"eval_procrustes": pose_record(
        "pose3d_full", 0.9, POSE_PROTOCOL | {"alignment": "procrustes"})})["eval_procrustes"]
    records = collect_runs([*runs.values(), over])
    with pytest.raises(ValueError, match="different evaluation protocols") as err:
        pose3d_ablation(records, tmp_path / "out")
    msg = str(err.value)
    assert f'Differing: alignment = "root_scale" in {runs["pose3d_baseline"]}, ' in msg
    assert msg.endswith(f'{runs["pose3d_full"]} vs "procrustes" in {over}')
    assert "auc_mm" not in msg and "name" not in msg.split("Differing:")[1]  # only the differing key
    assert report_main(["ablation", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 2
    err_line = capsys.readouterr().err.strip().splitlines()[-1]
    assert err_line.startswith("error: ablation: the runs were scored under different evaluation protocols")
    assert not (tmp_path / "out" / "pose3d_ablation.md").exists()


DETECTION_PAIRS = {
    "detection": (detection_table, lambda: [det_record("det_handdetnet", 0.5), det_record("det_centernet", 0.4, "centernet")]),
    "detection_sides": (detection_sides_table, lambda: [
        det_record("det_duhandlocnet", 0.5, "duhandlocnet"),
        det_record("det_duhandlocnet_sides", 0.4, "duhandlocnet", classes="sides")]),
    "fusion": (fusion_table, lambda: [det_record("det_fusion", 0.5, fusion="rgb"),
                                      det_record("det_fusion", 0.4, fusion="fusion3")]),
}


@pytest.mark.parametrize("key, value", [("small_hand_area", 500.0), ("top_k", 10), ("protocol", "oxford")])
@pytest.mark.parametrize("table", sorted(DETECTION_PAIRS))
def test_detection_tables_refuse_runs_scored_with_different_settings(tmp_path, table, key, value):
    builder, make = DETECTION_PAIRS[table]
    records = make()
    records[1]["protocol"][key] = value  # the name stays detection_coco
    runs = write_runs(tmp_path / "runs", {"a": records[0], "b": records[1]})
    with pytest.raises(ValueError, match=f"different evaluation protocols.*Differing: {key} = ") as err:
        builder(collect_runs(runs.values()), tmp_path / "out")
    assert str(runs["a"]) in str(err.value) and str(runs["b"]) in str(err.value)


def test_protocol_labels_do_not_split_a_table_and_the_footnote_lists_every_key(tmp_path):
    a, b = det_record("det_handdetnet", 0.5), det_record("det_centernet", 0.4, "centernet")
    b["protocol"] |= {"name": "egohands_coco", "figure_score": 0.5}  # protocol=egohands: same numbers
    assert common_protocol([a, b], "detection")["top_k"] == 100
    runs = write_runs(tmp_path / "runs", {"a": a, "b": b})
    detection_table(collect_runs(runs.values()), tmp_path / "out")
    protocol = next(n for n in table_notes(tmp_path / "out" / "detection.md") if n.startswith("protocol"))
    assert ('figure_score=0.3 | 0.5 (test figure only), name="detection_coco" | "egohands_coco" (label), '
            'protocol="coco", small_hand_area=1500.0, top_k=100') in protocol

    ablation_runs(tmp_path / "pose")
    pose3d_ablation(collect_runs([tmp_path / "pose"]), tmp_path / "out")
    protocol = next(n for n in table_notes(tmp_path / "out" / "pose3d_ablation.md") if n.startswith("protocol"))
    for key in POSE_PROTOCOL:  # every key, not a selected few
        assert f"{key}=" in protocol
    assert 'palm_root=true' in protocol and 'auc_mm=[[0.0,50.0,20],[20.0,50.0,15]]' in protocol


# 2. honest column names and the ordering line -------------------------------------------------


def test_ablation_columns_say_what_each_number_measures_and_whether_the_order_reproduced(tmp_path):
    ablation_runs(tmp_path / "runs", aucs=(0.5, 0.7, 0.6, 0.8))  # ours: +bone below +cascade
    pose3d_ablation(collect_runs([tmp_path / "runs"]), tmp_path / "out")
    df = pd.read_csv(tmp_path / "out" / "pose3d_ablation.csv")
    assert {"ours: AUC 20-50mm (test split)", "ours: PCK@20mm (test split)",
            "paper A Fig. 9: 3D PCK (FreiHAND, threshold not stated)"} <= set(df.columns)
    assert df["paper A Fig. 9: 3D PCK (FreiHAND, threshold not stated)"].dropna().tolist() == [0.893, 0.929, 0.938, 0.955]
    order = next(n for n in table_notes(tmp_path / "out" / "pose3d_ablation.md") if n.startswith("row order"))
    assert ("paper baseline (2 HG + res + 2 FC) < +cascade < +bone loss < 3DHandPoseNet (cascade + bone); "
            "ours baseline (2 HG + res + 2 FC) < +bone loss < +cascade < 3DHandPoseNet (cascade + bone); "
            "paper's order reproduced: no (Spearman rank correlation +0.80, n = 4)") in order

    ablation_runs(tmp_path / "same", aucs=(0.5, 0.6, 0.7, 0.8))
    pose3d_ablation(collect_runs([tmp_path / "same"]), tmp_path / "out2")
    order = next(n for n in table_notes(tmp_path / "out2" / "pose3d_ablation.md") if n.startswith("row order"))
    assert "paper's order reproduced: yes (Spearman rank correlation +1.00, n = 4)" in order


def test_ordering_note_handles_ties_repeats_and_too_few_rows():
    note = ordering_note("x", [("A", 0.1, 1.0), ("B", 0.1, 2.0), ("A", 0.3, 1.0), ("C", None, 3.0)])
    assert "paper A < B; ours B < A" in note and "reproduced: no" in note  # A's mean 0.2
    assert "ours A = B" in ordering_note("x", [("A", 0.0, 1.0), ("B", 0.0, 2.0)])
    assert "not compared (1 row(s)" in ordering_note("x", [("A", 0.5, 1.0), ("B", 0.5, None)])


def test_ordering_note_judges_each_step_of_the_paper_order_against_the_seed_spread():
    items = [("A", 0.50, 1.0), ("B", 0.60, 2.0), ("C", 0.55, 3.0), ("D", 0.90, 4.0)]
    seeds = {"A": [0.49, 0.50, 0.51], "B": [0.59, 0.60, 0.61],   # B above A, far beyond the spread
             "C": [0.45, 0.55, 0.65],                             # C vs B: within the spread
             "D": [0.90]}                                         # n = 1: no spread
    note = ordering_note("x", items, seeds=seeds)
    assert "A < B: reproduced (+0.100, p=" in note
    assert "B < C: unresolved (-0.050, p=" in note and "C < D: unresolved (+0.350, n=1: no spread)" in note
    assert "1 of 3 steps reproduced beyond the spread, 0 reversed beyond it, 2 not resolved" in note
    reversed_note = ordering_note("x", items[:2], seeds={"A": [0.70, 0.71, 0.72], "B": [0.50, 0.51, 0.52]})
    assert "A < B: reversed" in reversed_note
    assert "seed spread" not in ordering_note("x", items, seeds={k: v[:1] for k, v in seeds.items()})  # one seed each


def test_detection_tables_name_each_column_and_compare_the_orders(tmp_path):
    runs = write_runs(tmp_path / "runs", {
        "centernet": det_record("det_centernet", 0.60, "centernet"),
        "handdetnet": det_record("det_handdetnet", 0.55),
        "duhandlocnet": det_record("det_duhandlocnet", 0.70, "duhandlocnet"),
    })
    detection_table(collect_runs(runs.values()), tmp_path / "out")
    df = pd.read_csv(tmp_path / "out" / "detection.csv")
    assert {"paper: Egohands AP@[.50:.95]", "paper: Oxford AP@[.50:.95]", "ours: AP@[.50:.95] (test split)",
            "ours: AP@.5 (test split)", "ours: frames/s (CPU, batch 1)"} <= set(df.columns)
    ours = df[df["source"] == "ours"]
    assert ours["paper: Egohands AP@[.50:.95]"].isna().all()  # a paper number never sits in our column
    assert df[df["source"] == "paper"]["ours: AP@[.50:.95] (test split)"].isna().all()
    order = next(n for n in table_notes(tmp_path / "out" / "detection.md") if n.startswith("row order"))
    assert ("Egohands AP@[.50:.95]" in order and "paper CenterNet < DuHandLocNet < HandDetNet; "
            "ours HandDetNet < CenterNet < DuHandLocNet; paper's order reproduced: no") in order

    oxford = {k: det_record(f"det_{k}", ap, k, protocol=DET_PROTOCOL | {"name": "oxford_hands", "protocol": "oxford"})
              for k, ap in (("centernet", 0.4), ("handdetnet", 0.5), ("duhandlocnet", 0.6))}
    detection_table(collect_runs(write_runs(tmp_path / "ox", oxford).values()), tmp_path / "out_ox")
    order = next(n for n in table_notes(tmp_path / "out_ox" / "detection.md") if n.startswith("row order"))
    assert "Oxford AP@[.50:.95]" in order and "paper's order reproduced: yes" in order


def test_sides_and_fusion_tables_name_each_column_and_compare_the_orders(tmp_path):
    runs = write_runs(tmp_path / "runs", {"duh": det_record("det_duhandlocnet", 0.5, "duhandlocnet")})
    detection_sides_table(collect_runs(runs.values()), tmp_path / "out")
    df = pd.read_csv(tmp_path / "out" / "detection_sides.csv")
    assert {"paper A Table 2: left AP@.5 (DualHands)", "ours: left AP@.5 (test split)",
            "ours: hand AP@[.50:.95] (test split)"} <= set(df.columns)
    order = next(n for n in table_notes(tmp_path / "out" / "detection_sides.md") if n.startswith("column order"))
    # paper: right .9786 < left .9843 < hand .9863; ours right .55 < left .60 < hand .70
    assert "paper right < left < hand; ours right < left < hand; paper's order reproduced: yes" in order

    fusion = {f: det_record("det_fusion", ap, fusion=f) for f, ap in (("rgb", 0.5), ("depth", 0.6), ("fusion3", 0.7))}
    fusion_table(collect_runs(write_runs(tmp_path / "fusion", fusion).values()), tmp_path / "out")
    df = pd.read_csv(tmp_path / "out" / "fusion.csv")
    assert {"ours: AP@[.50:.95] (test split)", "paper B Table V: AP@[.50:.95] (3MHand)"} <= set(df.columns)
    order = next(n for n in table_notes(tmp_path / "out" / "fusion.md") if n.startswith("row order"))
    assert "paper Depth < RGB < Fusion 3 (HSV, V = D); ours RGB < Depth < Fusion 3 (HSV, V = D)" in order
    assert "reproduced: no (Spearman rank correlation +0.50, n = 3)" in order


# 3. named errors ----------------------------------------------------------------------------------

BAD_FILES = {
    "truncated": (b'{"format": "handkit-metrics", "version": 1, "metr', "not valid JSON"),
    "empty": (b"", "not valid JSON"),
    "latin1": ('{"format": "handkit-metrics", "dataset": "m\u00fcnchen"}'.encode("latin-1"), "not UTF-8"),
    "list": (b"[1, 2]", "the JSON is a list, not an object"),
    "noformat": (b'{"version": 1, "metrics": {}}', "no 'format' field"),
    "nometrics": (b'{"format": "handkit-metrics", "version": 1}', "no 'metrics' object"),
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_read_metrics_names_the_file(tmp_path, kind):
    data, why = BAD_FILES[kind]
    (tmp_path / "metrics.json").write_bytes(data)
    with pytest.raises(ValueError, match=why) as err:
        read_metrics(tmp_path)
    assert str(err.value).startswith(f"{tmp_path / 'metrics.json'}: ")


@pytest.mark.parametrize("kind", ["truncated", "latin1", "list"])
def test_report_skips_a_bad_run_among_many_and_counts_it(tmp_path, capsys, kind):
    ablation_runs(tmp_path / "runs")
    bad = tmp_path / "runs" / "broken" / "metrics.json"
    bad.parent.mkdir()
    bad.write_bytes(BAD_FILES[kind][0])
    assert report_main(["ablation", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert f"warning: skipped {bad}: " in err and BAD_FILES[kind][1] in err
    notes = table_notes(tmp_path / "out" / "pose3d_ablation.md")
    assert any(n.startswith(f"skipped 1 of 5 metrics file(s): `{bad}`") for n in notes)
    assert len(pd.read_csv(tmp_path / "out" / "pose3d_ablation.csv")) == 4 + 1  # the 4 runs and the mean pose


def test_report_skips_a_record_missing_required_fields(tmp_path, capsys):
    runs = ablation_runs(tmp_path / "runs")
    rec = pose_record("pose3d_full", 0.9)
    del rec["protocol"], rec["summary"]
    write_metrics(tmp_path / "runs" / "old", rec)
    assert report_main(["ablation", *map(str, runs.values()), str(tmp_path / "runs" / "old"),
                        "--out", str(tmp_path / "out")]) == 0
    assert (f"warning: skipped {tmp_path / 'runs' / 'old' / 'metrics.json'}: the record lacks 'protocol', 'summary'"
            in capsys.readouterr().err)


def test_report_errors_name_the_file_and_exit_2(tmp_path, capsys):
    missing = tmp_path / "no_such_run"
    assert report_main(["ablation", str(missing), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {missing}: no such run folder or metrics file"

    bad = tmp_path / "only" / "metrics.json"
    bad.parent.mkdir()
    bad.write_bytes(BAD_FILES["truncated"][0])
    assert report_main(["ablation", str(bad.parent), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"error: no usable metrics file among the 1 found: {bad}: not valid JSON")
    assert "Traceback" not in "\n".join(err)

    (tmp_path / "empty").mkdir()
    assert report_main(["ablation", str(tmp_path / "empty"), "--out", str(tmp_path / "out")]) == 2
    assert "no metrics.json found" in capsys.readouterr().err


# 4. output guard in the CLI ---------------------------------------------------------------------


@pytest.mark.parametrize("kind", sorted(REPORTS))
def test_every_builder_accepts_force(kind):
    params = inspect.signature(report_builder(kind)).parameters
    assert params["force"].default is False


def test_report_refuses_foreign_files_unless_force(tmp_path, capsys):
    runs = ablation_runs(tmp_path / "runs")
    out = tmp_path / "out"
    out.mkdir()
    (out / "pose3d_ablation.md").write_text("my notes\n")
    assert report_main(["ablation", *map(str, runs.values()), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {out / 'pose3d_ablation.md'}: the file exists and no handkit tool wrote it")
    assert "--force" in err and (out / "pose3d_ablation.md").read_text() == "my notes\n"
    assert report_main(["ablation", *map(str, runs.values()), "--out", str(out), "--force"]) == 0
    assert "0.893" in (out / "pose3d_ablation.md").read_text()
    # now a handkit output: rebuilding needs no --force
    assert report_main(["ablation", *map(str, runs.values()), "--out", str(out)]) == 0


def test_report_refuses_an_out_folder_inside_an_input_run(tmp_path, capsys):
    runs = ablation_runs(tmp_path / "runs")
    for out in (runs["pose3d_full"], runs["pose3d_full"] / "reports"):
        assert report_main(["ablation", *map(str, runs.values()), "--out", str(out)]) == 2
        assert f"error: {out}: the output" in capsys.readouterr().err
    # a metrics file as input stands for its run folder
    inside = runs["pose3d_full"] / "reports"
    assert report_main(["ablation", str(runs["pose3d_full"] / "metrics.json"), "--out", str(inside)]) == 2
    assert "lies inside the input" in capsys.readouterr().err
    assert not inside.exists()


def test_detection_examples_figure_goes_through_the_output_guard(tmp_path):
    runs = write_runs(tmp_path / "runs", {"a": det_record("det_handdetnet", 0.5)})
    cv2.imwrite(str(runs["a"] / "detections_test.png"), np.full((16, 24, 3), 128, np.uint8))
    out = tmp_path / "out"
    out.mkdir()
    (out / "detection_examples.png").write_bytes(b"someone's figure")
    with pytest.raises(OutputError, match="detection_examples.png: the file exists and no handkit tool wrote it"):
        detection_table(collect_runs(runs.values()), out)
    assert (out / "detection_examples.png").read_bytes() == b"someone's figure"
    paths = detection_table(collect_runs(runs.values()), out, force=True)
    assert out / "detection_examples.png" in paths
    assert cv2.imread(str(out / "detection_examples.png")).shape == (16 + 22, 24, 3)
    assert "detection_examples.png" in json.loads((out / LEDGER).read_text())
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]


def test_report_main_turns_sigterm_into_a_clean_exit(tmp_path):
    runs = ablation_runs(tmp_path / "runs")
    before = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        assert report_main(["ablation", *map(str, runs.values()), "--out", str(tmp_path / "out")]) == 0
        handler = signal.getsignal(signal.SIGTERM)
        assert callable(handler)
        with pytest.raises(SystemExit) as exc:
            handler(signal.SIGTERM, None)
        assert exc.value.code == 128 + signal.SIGTERM
    finally:
        signal.signal(signal.SIGTERM, before)


# 5. runs of other tasks --------------------------------------------------------------------------


def test_ablation_skips_a_detector_run_in_the_same_folder(tmp_path, capsys):
    ablation_runs(tmp_path / "runs")
    det = write_runs(tmp_path / "runs", {"det": det_record("det_centernet", 0.5, "centernet")})["det"]
    assert report_main(["ablation", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert f"warning: skipped {det / 'metrics.json'}: task 'DetectionTask', not a Pose3DTask run" in err
    df = pd.read_csv(tmp_path / "out" / "pose3d_ablation.csv")
    assert len(df) == 4 + 1
    notes = table_notes(tmp_path / "out" / "pose3d_ablation.md")
    assert any(n.startswith("skipped 1 of 5 metrics file(s)") and "DetectionTask" in n for n in notes)


def test_detection_tables_take_only_their_runs(tmp_path, capsys):
    runs = write_runs(tmp_path / "runs", {
        "pose": pose_record("pose3d_full", 0.8),
        "centernet": det_record("det_centernet", 0.5, "centernet"),  # data.fusion=rgb by default: not a fusion run
        "rgb": det_record("det_fusion", 0.6, fusion="rgb"),
        "fusion3": det_record("det_fusion", 0.7, fusion="fusion3"),
    })
    assert report_main(["detection", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    assert f"skipped {runs['pose'] / 'metrics.json'}: task 'Pose3DTask', not a DetectionTask run" in capsys.readouterr().err
    df = pd.read_csv(tmp_path / "out" / "detection.csv")
    assert sorted(df[df["source"] == "ours"]["model"]) == ["CenterNet", "HandDetNet",
                                                           "HandDetNet (Fusion 3 (HSV, V = D) input)"]

    assert report_main(["fusion", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert f"skipped {runs['centernet'] / 'metrics.json'}: not a fusion run (experiment 'det_centernet'" in err
    assert pd.read_csv(tmp_path / "out" / "fusion.csv")["input"].tolist() == ["RGB", "Fusion 3 (HSV, V = D)"]
    notes = table_notes(tmp_path / "out" / "fusion.md")
    assert any(n.startswith("skipped 2 of 4 metrics file(s)") for n in notes)

    assert report_main(["detection_sides", str(runs["centernet"]), "--out", str(tmp_path / "out")]) == 2
    assert "no usable DetectionTask run" in capsys.readouterr().err


# 6. number formats, mixed folders, seeds -----------------------------------------------------------


def md_rows(md_path) -> list[list[str]]:
    """The Markdown table's rows (header first), cells stripped."""
    lines = [line for line in md_path.read_text().splitlines() if line.startswith("|")]
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines if not line.startswith("|:")]


def test_numbers_are_formatted_per_kind_and_the_csv_keeps_full_precision(tmp_path):
    rec = pose_record("pose3d_full", 0.61234)
    rec["metrics"]["test"]["mean_epe_mm"] = 33.8766
    det = det_record("det_handdetnet", 0.51234)
    det["speed"]["fps_batch1"] = 23.456
    runs = write_runs(tmp_path / "runs", {"pose": rec, "det": det})
    pose3d_ablation(collect_runs([runs["pose"]]), tmp_path / "out")
    header, *rows = md_rows(tmp_path / "out" / "pose3d_ablation.md")
    row = dict(zip(header, rows[0]))
    assert row["ours: AUC 20-50mm (test split)"] == "0.612" and row["ours: mean EPE mm (test split)"] == "33.9"
    assert row["steps"] == "4" and row["params (M)"] == "2.00"
    assert "runs (seeds)" not in header  # one run per row: no spread columns
    assert any(n.startswith("one run per row (n=1): no seed spread") for n in table_notes(tmp_path / "out" / "pose3d_ablation.md"))
    csv = pd.read_csv(tmp_path / "out" / "pose3d_ablation.csv")
    assert csv["ours: AUC 20-50mm (test split)"][0] == 0.61234 and csv["ours: mean EPE mm (test split)"][0] == 33.8766
    detection_table(collect_runs([runs["det"]]), tmp_path / "out")
    header, *rows = md_rows(tmp_path / "out" / "detection.md")
    ours = dict(zip(header, rows[-1]))
    assert ours["ours: AP@[.50:.95] (test split)"] == "0.512" and ours["ours: frames/s (CPU, batch 1)"] == "23"
    paper = dict(zip(header, rows[0]))  # the papers' frames/s are integers, their AP has 3 decimals
    assert paper["paper: frames/s (2x TITAN RTX)"] == "6" and len(paper["paper: Egohands AP@[.50:.95]"]) == 5
    tex = (tmp_path / "out" / "detection.tex").read_text()
    assert "AP@[.50:.95] (test split)" in tex and "0.512" in tex and "synth\\_scenes" in tex


def test_reports_take_their_runs_from_a_folder_of_every_kind(tmp_path, capsys):
    ablation_runs(tmp_path / "runs")
    gesture = {"task": "GestureTask", "experiment": "cls_rgb", "dataset": "/d", "protocol": {}, "summary": {},
               "metrics": {"test": {"accuracy": 0.5}}}
    teleop = {"kind": "teleop", "task": "teleop", "scenario": "circle", "metrics": {"track_mean_mm": 1.0},
              "benchmark": {}, "summary": {"seed": 0}}
    other = write_runs(tmp_path / "runs", {"det": det_record("det_centernet", 0.5, "centernet"), "cls": gesture,
                                           "tel": teleop})
    assert report_main(["ablation", str(tmp_path / "runs"), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert f"skipped {other['cls'] / 'metrics.json'}: task 'GestureTask', not a Pose3DTask run" in err
    assert f"skipped {other['tel'] / 'metrics.json'}: kind 'teleop', not a Pose3DTask run" in err
    notes = table_notes(tmp_path / "out" / "pose3d_ablation.md")
    assert any(n.startswith("skipped 3 of 7 metrics file(s)") for n in notes)
    assert len(pd.read_csv(tmp_path / "out" / "pose3d_ablation.csv")) == 4 + 1
    # no fusion run among them: an error naming why each was left out, and no table
    assert report_main(["fusion", str(tmp_path / "runs"), "--out", str(tmp_path / "fusion")]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: fusion: no usable DetectionTask run among the 7 metrics file(s)")
    assert "not a fusion run (experiment 'det_centernet' on the RGB input" in err
    assert not (tmp_path / "fusion").exists()
    # the teleop table takes the teleop run and says what it skipped
    assert report_main(["teleop", str(tmp_path / "runs"), "--out", str(tmp_path / "tel")]) == 0
    assert "not a teleop metrics record (kind=None, task='Pose3DTask')" in capsys.readouterr().err
    assert any(n.startswith("skipped 6 of 7 metrics file(s)") for n in table_notes(tmp_path / "tel" / "teleop_b8.md"))


def seed_runs(root, variants: dict[str, tuple[str, tuple[float, ...]]], make, config=None, in_record=False):
    """One run folder per (variant, seed) with its config.yaml (seed, output paths, ``config``) and no
    seed in the record; ``in_record``: the seed in the record's ``reproducibility`` and no config.yaml."""
    folders = {}
    for name, (exp, values) in variants.items():
        for seed, v in enumerate(values):
            rec = make(exp, v)
            if in_record:
                rec["reproducibility"] = {"seed": seed, "torch_threads": 2, "deterministic": False}
            folder = write_metrics(root / f"{name}_s{seed}", rec).parent
            folders[(name, seed)] = folder
            if in_record:
                continue
            cfg = {"seed": seed, "paths": {"output_dir": str(folder)}, "experiment_name": exp,
                   "callbacks": {"ckpt": {"dirpath": f"{folder}/checkpoints"}}, **(config or {})}
            (folder / "config.yaml").write_text(yaml.safe_dump(cfg))
    return folders


def test_ablation_over_three_seeds_reports_mean_std_n_and_the_welch_test(tmp_path, monkeypatch):
    variants = {"base": ("pose3d_baseline", (0.60, 0.61, 0.62)), "cascade": ("pose3d_cascade", (0.70, 0.71, 0.69)),
                "bone": ("pose3d_bone", (0.63, 0.59, 0.61))}
    seed_runs(tmp_path / "runs", variants, pose_record)
    plotted = {}
    monkeypatch.setattr("handkit.reports.tables.plot_pck_curves",
                        lambda curves, out, title, force=False: plotted.update(curves) or out)
    pose3d_ablation(collect_runs([tmp_path / "runs"]), tmp_path / "out")
    header, *rows = md_rows(tmp_path / "out" / "pose3d_ablation.md")
    table = {r[0]: dict(zip(header, r)) for r in rows}
    auc, vs = "ours: AUC 20-50mm (test split)", "vs baseline: AUC 20-50mm"
    assert len(rows) == 3 + 1  # one row per variant and the mean pose
    assert table["baseline (2 HG + res + 2 FC)"][auc] == "0.610 ± 0.010"
    assert table["+cascade"][auc] == "0.700 ± 0.010" and table["+bone loss"][auc] == "0.610 ± 0.020"
    assert table["+cascade"]["runs (seeds)"] == "3 (seeds 0, 1, 2)"
    assert table["baseline (2 HG + res + 2 FC)"][vs] == "baseline"
    p_cascade = stats.ttest_ind([0.70, 0.71, 0.69], [0.60, 0.61, 0.62], equal_var=False).pvalue
    assert table["+cascade"][vs] == f"+0.090; p={p_cascade:.2g} < 0.05: exceeds the seed spread (better)"
    assert table["+bone loss"][vs] == "+0.000; p=1 >= 0.05: within the seed spread"
    notes = table_notes(tmp_path / "out" / "pose3d_ablation.md")
    assert any("Welch's t-test (scipy.stats.ttest_ind, equal_var=False, two-sided)" in n and "p < 0.05" in n
               for n in notes)
    csv = pd.read_csv(tmp_path / "out" / "pose3d_ablation.csv").set_index("model")
    assert csv.loc["+bone loss", auc] == pytest.approx(0.61)
    assert csv.loc["+bone loss", f"{auc} std"] == pytest.approx(np.std([0.63, 0.59, 0.61], ddof=1))
    assert csv.loc["+bone loss", f"{auc} per seed"] == "0.63;0.59;0.61"  # seeds 0, 1, 2
    band = plotted["+cascade"]
    assert band["pck_curve"][-1] == pytest.approx(0.70) and band["pck_std"][-1] == pytest.approx(0.01)

    # one more baseline run with another learning rate: its own row (n=1), labelled by what differs
    extra = seed_runs(tmp_path / "runs", {"lr": ("pose3d_baseline", (0.9,))}, pose_record,
                      config={"task": {"optimizer": {"lr": 0.01}}})
    pose3d_ablation(collect_runs([tmp_path / "runs"]), tmp_path / "out2")
    header, *rows = md_rows(tmp_path / "out2" / "pose3d_ablation.md")
    labels = [r[0] for r in rows]
    assert "baseline (2 HG + res + 2 FC) [task.optimizer.lr=0.01]" in labels
    assert "baseline (2 HG + res + 2 FC) [task.optimizer.lr=(absent)]" in labels
    lone = dict(zip(header, rows[labels.index("baseline (2 HG + res + 2 FC) [task.optimizer.lr=0.01]")]))
    assert lone[auc] == "0.900" and lone[vs] == "+0.290; n=1, no spread"
    assert lone["runs (seeds)"] == "1 (seed 0)" and str(extra[("lr", 0)]) in " ".join(table_notes(tmp_path / "out2" / "pose3d_ablation.md"))


def test_fusion_and_detection_tables_over_seeds(tmp_path):
    variants = {"rgb": ("rgb", (0.50, 0.52, 0.51)), "depth": ("depth", (0.51, 0.49, 0.53)),
                "fusion3": ("fusion3", (0.70, 0.72, 0.71))}
    seed_runs(tmp_path / "runs", variants, lambda fusion, ap: det_record("det_fusion", ap, fusion=fusion),
              in_record=True)
    fusion_table(collect_runs([tmp_path / "runs"]), tmp_path / "out")
    header, *rows = md_rows(tmp_path / "out" / "fusion.md")
    table = {r[0]: dict(zip(header, r)) for r in rows}
    vs = "vs baseline: AP@[.50:.95]"
    assert table["RGB"]["ours: AP@[.50:.95] (test split)"] == "0.510 ± 0.010" and table["RGB"][vs] == "baseline"
    assert "within the seed spread" in table["Depth"][vs]
    assert "exceeds the seed spread (better)" in table["Fusion 3 (HSV, V = D)"][vs]
    assert any(n == "baseline row: the RGB input." for n in table_notes(tmp_path / "out" / "fusion.md"))
    detection_table(collect_runs([tmp_path / "runs"]), tmp_path / "det")
    csv = pd.read_csv(tmp_path / "det" / "detection.csv")
    ours = csv[csv["source"] == "ours"]
    assert len(ours) == 3 and ours["runs (seeds)"].tolist() == ["3 (seeds 0, 1, 2)"] * 3
    rgb = ours.set_index("model").loc["HandDetNet"]
    assert rgb["ours: AP@[.50:.95] (test split) per seed"] == "0.5;0.52;0.51"
