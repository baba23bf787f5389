"""``handkit-report gestures`` on hand-built gesture metrics files (no training): paper B Tables VI-VII
beside ours, leave-one-subject-out groups, runs never averaged across data or class sets, skipped runs,
per-class table and confusion PNGs, runs over seeds (mean ± std, n, per-seed CSV values, Welch's test)."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy import stats

from handkit.cli.report import main as report_main
from handkit.metrics.record import write_metrics
from handkit.outputs import OutputError
from handkit.reports.gestures import gesture_tables
from handkit.reports.tables import collect_runs

#: the test curves of a CPU-preset HandClasNet run (experiment=cls_handclasnet) on synthetic gestures
CLASSES = ["5", "C", "7", "F", "O", "R", "D", "A", "1", "V", "Y", "L"]
CONFUSION = [
    [20, 0, 0, 4, 0, 0, 0, 0, 0, 1, 1, 0], [1, 10, 0, 0, 4, 0, 1, 2, 0, 0, 1, 0], [1, 0, 22, 2, 0, 0, 0, 0, 0, 0, 2, 0],
    [2, 0, 1, 17, 0, 0, 0, 0, 0, 3, 1, 0], [0, 10, 0, 0, 12, 0, 0, 5, 0, 0, 0, 0], [0, 0, 0, 0, 0, 22, 7, 0, 4, 1, 0, 0],
    [0, 1, 1, 0, 1, 1, 22, 2, 6, 0, 1, 0], [0, 1, 0, 0, 4, 0, 3, 16, 0, 0, 0, 0], [0, 1, 0, 0, 0, 9, 7, 0, 13, 0, 1, 0],
    [0, 1, 1, 0, 0, 1, 0, 0, 0, 16, 0, 0], [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 16, 0], [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 24],
]
#: that run's metrics.json (curves.val left out), as handkit-train wrote it
REAL_RECORD = {
    "task": "GestureTask", "experiment": "cls_handclasnet", "dataset": "data/synth_gestures_96_n3000_s0_tilt30",
    "protocol": {"classes": "synth_presets", "name": "top1"},
    "metrics": {
        "test": {"accuracy": 0.6840391159057617, "accuracy_depth": 0.5472312569618225,
                 "accuracy_rgb": 0.6482084393501282, "loss": 2.894775867462158, "macro_f1": 0.6910159587860107},
        "val": {"accuracy": 0.7087719440460205, "accuracy_depth": 0.5263158082962036,
                "accuracy_rgb": 0.680701732635498, "loss": 2.2494373321533203, "macro_f1": 0.7082858681678772},
    },
    "speed": {"fps_batch1": 106.75136748366289, "input_size": 64.0, "ms_batch1": 9.367561498947907, "threads": 2.0},
    "summary": {
        "codec": {},
        "data": {"_target_": "handkit.data.gesture_datamodule.GestureDataModule",
                 "augment": {"blur": 0.1, "color_jitter": 0.8, "hflip": 0.5, "noise": 0.2, "scale": 0.1, "shift": 0.05},
                 "batch_size": 32, "cache_images": True, "classes": "synth_presets", "gate_mm": 200.0, "input_size": 64,
                 "margin_px": 5.0, "num_workers": 0, "root": "./data/synth_gestures_96_n3000_s0_tilt30",
                 "subject_split": None, "synth": {"image_size": 96, "kind": "gestures", "max_tilt_deg": 30, "n": 3000,
                                                  "seed": 0},
                 "val_fraction": 0.1},
        "epochs": 6, "fit_seconds": 175.97, "global_step": 400, "loss": {"joint": False},
        "model": {"_target_": "handkit.models.create_model", "backbone": "tinynet_e", "drop_rate": 0.1,
                  "input_size": 64, "name": "handclasnet", "num_classes": 12, "streams": ["rgb", "depth"],
                  "weights": None},
        "parameters": 1554112,
    },
}
EXPERIMENTS = {("rgb",): "cls_rgb", ("depth",): "cls_depth", ("rgb", "depth"): "cls_handclasnet"}


def curves(confusion=CONFUSION, labels=CLASSES) -> dict:
    support = [sum(row) for row in confusion]
    per_class = [row[i] / n if n else float("nan") for i, (row, n) in enumerate(zip(confusion, support))]
    return {"classes": list(labels), "confusion": confusion, "per_class_accuracy": per_class, "support": support}


def gesture_record(streams=("rgb", "depth"), acc: float | None = None, subject: str | None = None,
                   classes: str = "synth_presets", dataset: str | None = None, labels=CLASSES, confusion=CONFUSION,
                   fps: float = 106.75136748366289) -> dict:
    """REAL_RECORD as a run of ``streams`` with test accuracy ``acc`` (None: the real one), holding out
    ``subject`` (None: the dataset's split column), on ``classes`` / ``dataset``."""
    rec = copy.deepcopy(REAL_RECORD)
    rec["experiment"] = EXPERIMENTS[tuple(streams)]
    rec["summary"]["model"]["streams"] = list(streams)
    rec["summary"]["model"]["num_classes"] = len(labels)
    rec["protocol"]["classes"] = rec["summary"]["data"]["classes"] = classes
    if dataset is not None:
        rec["dataset"] = rec["summary"]["data"]["root"] = dataset
    if subject is not None:
        rec["summary"]["data"]["subject_split"] = {"test": [subject], "val": None}
    for stage in ("test", "val"):
        m = rec["metrics"][stage]
        if acc is not None:
            m["accuracy"], m["macro_f1"] = acc, acc - 0.01
            if len(streams) > 1:
                m["accuracy_rgb"], m["accuracy_depth"] = acc - 0.05, acc - 0.1
        if len(streams) == 1:
            del m["accuracy_rgb"], m["accuracy_depth"]
    rec["curves"] = {"test": curves(confusion, labels)}
    rec["speed"]["fps_batch1"] = fps
    return rec


def pose_record() -> dict:
    stage = {"auc_20_50": 0.5, "pck@20": 0.3, "mean_epe_mm": 30.0, "median_epe_mm": 25.0}
    return {"task": "Pose3DTask", "experiment": "pose3d_full", "dataset": "/data/synth_crops",
            "protocol": {"name": "rhd_hand3d"}, "metrics": {"test": stage},
            "summary": {"global_step": 4, "model": {"name": "pose3dnet"}}}


LOSO = {"A": 0.90, "B": 0.80, "C": 0.70, "D": 0.60, "E": 0.85}  # mean 0.77


def write_runs(root, records: dict[str, dict]) -> dict:
    return {name: write_metrics(root / name, rec).parent for name, rec in records.items()}


def table_notes(md_path) -> list[str]:
    return [line[2:] for line in md_path.read_text().splitlines() if line.startswith("- ")]


def read(path) -> pd.DataFrame:
    """A CSV as text cells (full precision)."""
    return pd.read_csv(path, dtype=str, keep_default_na=False)


def shown(md_path) -> pd.DataFrame:
    """The Markdown table as shown (formatted text cells)."""
    lines = [line for line in md_path.read_text().splitlines() if line.startswith("|") and not line.startswith("|:")]
    rows = [[c.strip() for c in line.strip()[1:-1].split("|")] for line in lines]
    return pd.DataFrame(rows[1:], columns=rows[0])


def paper_b_runs(root) -> dict:
    records = {"rgb": gesture_record(("rgb",), 0.6123, fps=240.2), "depth": gesture_record(("depth",), 0.5234),
               "fused": gesture_record(), "pose": pose_record()}
    records |= {f"loso/{s}": gesture_record(acc=acc, subject=s) for s, acc in LOSO.items()}
    return write_runs(root, records)


def test_gestures_report_puts_paper_rows_beside_ours_with_a_loso_group(tmp_path, capsys):
    runs = paper_b_runs(tmp_path / "runs")
    out = tmp_path / "out"
    assert report_main(["gestures", str(tmp_path / "runs"), "--out", str(out)]) == 0
    print((out / "gestures.md").read_text())  # shown with pytest -s
    err = capsys.readouterr().err
    pose_file = runs["pose"] / "metrics.json"
    assert f"warning: skipped {pose_file}: task 'Pose3DTask', not a GestureTask run" in err

    df = shown(out / "gestures.md").set_index(["source", "model", "split"])
    paper = df.loc["paper B Table VI"]
    assert paper["paper: accuracy %"].tolist() == ["93.6", "87.9", "95.1"]
    assert paper["paper: frames/s (2x TITAN RTX)"].tolist() == ["681", "681", "603"]
    assert set(paper["timed on"]) == {"2x TITAN RTX"} and set(paper["backbone"]) == {"efficientnet_b5"}
    acc, fps = "ours: accuracy % (test split)", "ours: frames/s (batch 1, eager PyTorch)"
    ours = df.loc["ours"]
    split = "the dataset's split column"
    assert ours.loc[("RGB-EfficientNet", split), [acc, fps]].tolist() == ["61.2", "240"]
    assert ours.loc[("Depth-EfficientNet", split), acc] == "52.3"
    fused = ours.loc[("HandClasNet", split)]
    assert fused[[acc, "ours: macro F1 % (test split)", fps, "timed on", "steps", "backbone", "input size"]].tolist() \
        == ["68.4", "69.1", "107", "CPU, 2 thread(s)", "400", "tinynet_e", "64x64"]
    assert fused[["ours: RGB stream of the fused model, accuracy %",
                  "ours: depth stream of the fused model, accuracy %"]].tolist() == ["64.8", "54.7"]
    assert ours.loc[("RGB-EfficientNet", split), "ours: RGB stream of the fused model, accuracy %"] == ""
    loso = ours.loc[("HandClasNet", "leave-one-subject-out, 5 folds (A, B, C, D, E)")]
    assert loso[[acc, "folds"]].tolist() == ["77.0", "5"]
    assert [loso[f"ours: accuracy % (test split), held-out subject {s}"] for s in LOSO] == ["90.0", "80.0", "70.0", "60.0", "85.0"]
    assert loso["ours: RGB stream of the fused model, accuracy %"] == "72.0"  # mean of acc - 0.05
    assert len(ours) == 4  # rgb, depth, fused, one LOSO row
    csv = read(out / "gestures.csv").set_index(["source", "model", "split"]).loc["ours"]  # numbers at full precision
    assert float(csv.loc[("RGB-EfficientNet", split), acc]) == pytest.approx(61.23)
    assert csv.loc[("RGB-EfficientNet", split), fps] == "240.2"
    assert float(csv.loc[("HandClasNet", split), acc]) == pytest.approx(100 * 0.6840391159057617, abs=1e-12)
    assert "runs (seeds)" not in df.columns and not any(c.endswith((" std", " per seed")) for c in csv.columns)

    md = (out / "gestures.md").read_text()
    notes = table_notes(out / "gestures.md")
    assert any(n.startswith("one run per row (n=1): no seed spread is shown") for n in notes)
    assert any(n.startswith(f"skipped 1 of 9 metrics file(s): `{pose_file}` (task 'Pose3DTask'") for n in notes)
    assert any("on 2 CPU thread(s)" in n and "do not compare" in n for n in notes)
    assert any(n.startswith("paper (paper B Table VI): fingerspelling5") and "synth_presets (12 classes)" in n
               for n in notes)
    names = ["depth", "fused", "loso_A", "loso_B", "loso_C", "loso_D", "loso_E", "rgb"]
    for name in names:
        png = out / f"gestures_confusion_{name}.png"
        assert png.stat().st_size > 0 and f"({png.name})" in md
    assert "pose" not in {p.stem for p in out.glob("gestures_confusion_*.png")}
    assert (out / "gestures.tex").read_text().count("TITAN RTX") >= 3

    sota = shown(out / "gestures_sota.md")
    paper_col = "paper B Table VII: average accuracy % (fingerspelling5)"
    assert dict(zip(sota["method"][:5], sota[paper_col][:5])) == {
        "Wenjin Tao [35]": "92.7", "Qing Gao [34]": "93.3", "Yong Hu [37]": "93.6", "Shih-Hung Yang [38]": "94.1",
        "HandClasNet": "95.1"}
    mine = sota[sota["source"] == "ours"]
    assert mine["method"].tolist() == ["HandClasNet", "HandClasNet"]
    assert sorted(mine[acc]) == ["68.4", "77.0"] and set(mine[paper_col]) == {""}
    assert "leave-one-subject-out, 5 folds (A, B, C, D, E)" in mine["split"].tolist()

    per_class = shown(out / "gestures_per_class.md").set_index("class")
    assert per_class.index.tolist() == CLASSES
    assert per_class.loc["Y", "fused (HandClasNet): accuracy %"] == "100.0"
    assert per_class.loc["1", "fused (HandClasNet): accuracy %"] == "41.9"
    assert per_class.loc["R", "rgb (RGB-EfficientNet): support"] == "34"
    class_notes = table_notes(out / "gestures_per_class.md")
    assert any("highest 99 % (d, m, u, y), lowest 85 % (v)" in n for n in class_notes)
    assert any(n.startswith("ours fused (HandClasNet, synth_presets (12 classes)): highest 100.0 % (Y), lowest 41.9 % (1)")
               for n in class_notes)


def test_runs_on_other_data_class_sets_or_repeated_subjects_are_not_averaged(tmp_path):
    letters = list("abcdefghiklm")
    empty_row = [[0] * 12] + CONFUSION[1:]  # class "5" has no test sample
    write_runs(tmp_path / "runs", {
        "x/A": gesture_record(acc=0.9, subject="A"), "x/B": gesture_record(acc=0.7, subject="B"),
        "x/A_repeat": gesture_record(acc=0.5, subject="A"),
        "y/A": gesture_record(acc=0.5, subject="A", classes="letters", labels=letters),
        "y/B": gesture_record(acc=0.3, subject="B", classes="letters", labels=letters, confusion=empty_row),
        "z/C": gesture_record(acc=0.2, subject="C", dataset="data/other_gestures"),
    })
    out = tmp_path / "out"
    gesture_tables(collect_runs([tmp_path / "runs"]), out)
    ours = shown(out / "gestures.md")
    ours = ours[ours["source"] == "ours"].set_index(["data", "classes", "split"])
    acc = "ours: accuracy % (test split)"
    x, y = "synth_gestures_96_n3000_s0_tilt30 (synthetic)", ("synth_presets (12 classes)", "letters (12 classes)")
    assert ours.loc[(x, y[0], "leave-one-subject-out, 2 folds (A, B)"), [acc, "folds"]].tolist() == ["80.0", "2"]
    assert ours.loc[(x, y[0], "held-out subject A"), [acc, "folds"]].tolist() == ["50.0", "1"]  # A met twice
    assert ours.loc[(x, y[1], "leave-one-subject-out, 2 folds (A, B)"), acc] == "40.0"
    assert ours.loc[("other_gestures (synthetic)", y[0], "held-out subject C"), acc] == "20.0"
    assert len(ours) == 4
    notes = table_notes(out / "gestures.md")
    assert any(n.startswith("protocols differ between rows") and '"classes": "letters"' in n for n in notes)
    per_class = shown(out / "gestures_per_class.md").set_index("class")
    assert per_class.index.tolist() == CLASSES + letters  # one row per label, never merged across class sets
    assert per_class.loc["5", "y/B (HandClasNet): support"] == ""  # not in that class set
    assert per_class.loc["a", "y/B (HandClasNet): accuracy %"] == ""  # no test sample of "a"
    assert per_class.loc["a", "y/B (HandClasNet): support"] == "0"


def seeded(rec: dict, seed: int) -> dict:
    """``rec`` as handkit-train records a run of ``seed``."""
    rec["reproducibility"] = {"seed": seed, "torch_threads": 2, "deterministic": False}
    return rec


def test_gesture_tables_over_three_seeds_report_mean_std_n_and_the_welch_test(tmp_path, monkeypatch):
    variants = {"rgb": (("rgb",), (0.60, 0.61, 0.62)), "depth": (("depth",), (0.63, 0.59, 0.61)),
                "fused": (("rgb", "depth"), (0.70, 0.71, 0.69))}
    records = {f"{name}_s{seed}": seeded(gesture_record(streams, acc, fps=100.0 + seed), seed)
               for name, (streams, accs) in variants.items() for seed, acc in enumerate(accs)}
    lone = seeded(gesture_record(("depth",), 0.65), 0)
    lone["summary"]["model"]["drop_rate"] = 0.3  # another setting: its own row, one seed
    folds = {"A": (0.90, 0.80, 0.85), "B": (0.70, 0.60, 0.65)}  # per seed, the LOSO mean: 80, 70, 75
    runs = write_runs(tmp_path / "runs", {**records, "lone": lone, **{
        f"loso/{subject}_s{seed}": gesture_record(acc=acc, subject=subject)
        for subject, accs in folds.items() for seed, acc in enumerate(accs)}})
    for subject in folds:  # the LOSO runs' seeds come from their config.yaml (as handkit-train -m writes it)
        for seed in range(3):
            folder = runs[f"loso/{subject}_s{seed}"]
            (folder / "config.yaml").write_text(yaml.safe_dump({
                "seed": seed, "paths": {"output_dir": str(folder)},
                "data": {"subject_split": {"test": [subject], "val": None}}}))
    drawn = []  # the confusion PNGs are tested above; here only counted
    monkeypatch.setattr("handkit.reports.gestures.plot_confusion",
                        lambda confusion, labels, out, title, force=False: drawn.append(out) or out)
    out = tmp_path / "out"
    gesture_tables(collect_runs([tmp_path / "runs"]), out)

    table = shown(out / "gestures.md")
    ours = table[table["source"] == "ours"].set_index(["model", "split"])
    acc, vs, split = "ours: accuracy % (test split)", "vs baseline: accuracy %", "the dataset's split column"
    assert len(ours) == 5  # rgb, depth, the lone depth run, fused, one LOSO row
    rgb, fused = ours.loc[("RGB-EfficientNet", split)], ours.loc[("HandClasNet", split)]
    assert rgb[[acc, "runs (seeds)", vs]].tolist() == ["61.0 ± 1.0", "3 (seeds 0, 1, 2)", "baseline"]
    p_fused = stats.ttest_ind([70, 71, 69], [60, 61, 62], equal_var=False).pvalue
    assert fused[acc] == "70.0 ± 1.0" and p_fused < 0.05
    assert fused[vs] == f"+9.0; p={p_fused:.2g} < 0.05: exceeds the seed spread (better)"
    assert fused["ours: frames/s (batch 1, eager PyTorch)"] == "101 ± 1"
    depth = ours.loc[("Depth-EfficientNet", split)]  # the 3-seed row and the lone drop_rate=0.3 row
    assert depth[acc].tolist() == ["61.0 ± 2.0", "65.0"]
    assert depth[vs].tolist() == ["+0.0; p=1 >= 0.05: within the seed spread", "+4.0; n=1, no spread"]
    assert depth["runs (seeds)"].tolist() == ["3 (seeds 0, 1, 2)", "1 (seed 0)"]
    loso = ours.loc[("HandClasNet", "leave-one-subject-out, 2 folds (A, B)")]  # folds are not seeds
    assert loso[[acc, "folds", "runs (seeds)", vs]].tolist() == ["75.0 ± 5.0", "2", "3 (seeds 0, 1, 2)", "baseline"]
    assert [loso[f"{acc}, held-out subject {s}"] for s in folds] == ["85.0 ± 5.0", "65.0 ± 5.0"]

    csv = read(out / "gestures.csv")
    csv = csv[csv["source"] == "ours"].set_index(["model", "split"])
    depth_csv = csv.loc[("Depth-EfficientNet", split)].iloc[0]
    assert float(depth_csv[acc]) == pytest.approx(61.0)
    assert float(depth_csv[f"{acc} std"]) == pytest.approx(100 * np.std([0.63, 0.59, 0.61], ddof=1))
    assert [float(v) for v in depth_csv[f"{acc} per seed"].split(";")] == pytest.approx([63.0, 59.0, 61.0])
    loso_csv = csv.loc[("HandClasNet", "leave-one-subject-out, 2 folds (A, B)")]
    assert [float(v) for v in loso_csv[f"{acc} per seed"].split(";")] == pytest.approx([80.0, 70.0, 75.0])
    assert float(loso_csv[f"{acc} std"]) == pytest.approx(5.0)
    notes = table_notes(out / "gestures.md")
    assert any("Welch's t-test (scipy.stats.ttest_ind, equal_var=False, two-sided)" in n and "p < 0.05" in n
               and "(n = 1/3 per row" in n for n in notes)
    assert any(n.startswith("baseline rows of `vs baseline: accuracy %`") and "RGB-EfficientNet on synth_gestures"
               in n and "HandClasNet on synth_gestures_96_n3000_s0_tilt30 (synthetic), synth_presets (12 classes), "
               "leave-one-subject-out, 2 folds (A, B)" in n for n in notes)

    sota = shown(out / "gestures_sota.md")
    assert sota[sota["source"] == "ours"][[acc, "runs (seeds)"]].values.tolist() == [
        ["75.0 ± 5.0", "3 (seeds 0, 1, 2)"], ["70.0 ± 1.0", "3 (seeds 0, 1, 2)"]]
    per_class = shown(out / "gestures_per_class.md").set_index("class")
    name = "fused_s0 and 2 more seed(s) (HandClasNet)"
    assert per_class.loc["Y", f"{name}: accuracy %"] == "100.0 ± 0.0" and per_class.loc["Y", f"{name}: support"] == "16"
    assert "lone (Depth-EfficientNet): accuracy %" in per_class.columns
    assert len(set(drawn)) == 16  # still one confusion matrix per run


def test_teleop_gesture_runs_over_seeds(tmp_path):
    runs = {f"scripted_s{seed}": teleop_record("scripted") for seed in range(3)}
    runs |= {f"cl_s{seed}": teleop_record("closed_loop") for seed in range(3)}
    for seed, (name, rec) in enumerate(sorted(runs.items())):
        rec["summary"]["seed"] = seed % 3
        rec["metrics"]["gesture_accuracy"] = ((0.70, 0.72, 0.71) if name.startswith("cl") else (1.0, 0.99, 0.98))[seed % 3]
    write_runs(tmp_path / "runs", runs)
    out = tmp_path / "out"
    gesture_tables(collect_runs([tmp_path / "runs"]), out)
    df = shown(out / "gestures_teleop.md").set_index("gesture")
    s, c = "scripted", "closed_loop (cls_hc2)"
    assert df.loc["pooled", [f"{s}: {ACC}", f"{c}: {ACC}"]].tolist() == ["99.0 ± 1.0", "71.0 ± 1.0"]
    assert df.loc["C", f"{c}: {ACT}"] == "0.164 ± 0.000"
    notes = table_notes(out / "gestures_teleop.md")
    p = stats.ttest_ind([70, 72, 71], [100, 99, 98], equal_var=False).pvalue
    assert any(n.startswith("seeds: teleop runs equal in every recorded setting but the seed")
               and f"{s}: 3 (seeds 0, 1, 2), baseline" in n
               and f"{c}: 3 (seeds 0, 1, 2), -28.0; p={p:.2g} < 0.05: exceeds the seed spread (worse)" in n
               for n in notes)
    csv = read(out / "gestures_teleop.csv").set_index("gesture")
    assert [float(v) for v in csv.loc["pooled", f"{c}: {ACC} per seed"].split(";")] == pytest.approx([70, 72, 71])


def test_no_gesture_run_is_a_clear_error(tmp_path, capsys):
    no_curves = gesture_record()
    del no_curves["curves"]
    runs = write_runs(tmp_path / "runs", {"pose": pose_record(), "old": no_curves})
    with pytest.raises(ValueError, match=r"^gestures: no usable GestureTask run among the 2 metrics file\(s\)") as e:
        gesture_tables(collect_runs([tmp_path / "runs"]), tmp_path / "out")
    assert "not a GestureTask run" in str(e.value)
    assert f"{runs['old'] / 'metrics.json'}: no test curves (classes, per_class_accuracy" in str(e.value)
    assert report_main(["gestures", str(runs["pose"]), "--out", str(tmp_path / "out")]) == 2
    assert "error: gestures: no usable GestureTask run" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_confusion_pngs_go_through_the_output_guard(tmp_path):
    write_runs(tmp_path / "runs", {"rgb": gesture_record(("rgb",)), "fused": gesture_record()})
    out = tmp_path / "out"
    out.mkdir()
    (out / "gestures_confusion_rgb.png").write_bytes(b"my figure")
    with pytest.raises(OutputError, match="no handkit tool wrote it"):
        gesture_tables(collect_runs([tmp_path / "runs"]), out)
    assert (out / "gestures_confusion_rgb.png").read_bytes() == b"my figure"
    paths = gesture_tables(collect_runs([tmp_path / "runs"]), out, force=True)
    assert out / "gestures_confusion_rgb.png" in paths
    assert (out / "gestures_confusion_rgb.png").read_bytes().startswith(b"\x89PNG")


# --- teleop runs of the gestures scenario: the Table VIII "Number of hand gestures 7" row -----------------

#: the Table II postures as a teleop record stores them (mapping.postures)
POSTURES = {"5": ("relax", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), "C": ("hold", [0.9, 0.25, 0.75, 0.75, 0.75, 0.75]),
            "7": ("pinch", [1.1, 0.4, 0.85, 0.85, 0.0, 0.0]), "F": ("nip1", [1.15, 0.5, 1.05, 0.0, 0.0, 0.0]),
            "O": ("nip2", [1.2, 0.45, 0.95, 0.95, 0.95, 0.95]), "R": ("buckle1", [0.9, 0.55, 0.0, 0.0, 1.6, 1.6]),
            "D": ("buckle2", [1.0, 0.5, 0.0, 1.2, 1.2, 1.2])}
#: per gesture (accuracy, posture_cmd_err_rad, posture_err_rad) of two real handkit-teleop scenario=gestures runs
SCRIPTED_SCORES = {"5": (1.0, 0.0, 6.328537438077438e-05), "7": (1.0, 0.0, 0.09418034120546864),
                   "C": (1.0, 0.0, 0.139960646508873), "D": (1.0, 0.0, 0.014421089312543042),
                   "F": (1.0, 0.0, 0.03197737191295613), "O": (1.0, 0.0, 0.0983462967682278),
                   "R": (1.0, 0.0, 2.784359163743112e-05)}
CLOSED_LOOP_SCORES = {"5": (1.0, 0.0, 6.328537438077438e-05), "7": (1.0, 0.0, 0.07288620896429117),
                      "C": (0.5, 0.10416666666666664, 0.16432047335188318), "D": (1.0, 0.0, 0.03272005095445576),
                      "F": (0.0, 0.20416666666666666, 0.2520018113748867), "O": (1.0, 0.0, 0.07023575228592842),
                      "R": (0.5, 0.2916666666666667, 0.32574148032826195)}
#: the scenario part of those runs' config.yaml
GESTURES_CONFIG = ("scenario:\n  name: gestures\n  kind: gestures\n  gestures:\n  - '5'\n  - C\n  - '7'\n  - F\n"
                   "  - O\n  - R\n  - D\n  segment_s: 1.5\n  settle_s: 0.5\n")


def teleop_record(pilot: str = "scripted", scenario: str = "gestures") -> dict:
    """The metrics.json of a handkit-teleop run (per-arm metrics left out) as /tmp/tg_scripted and
    /tmp/tg_cl (pilot=closed_loop, a CPU-preset classifier) wrote it; ``scenario="circle"``: a move run."""
    mapping = {"arms": ["left", "right"], "camera_to_robot": [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
               "finger_open": [0.45, 0.45, 0.0, 0.0, 0.0, 0.0], "kg": [1.0] * 6, "ko": 1.0, "kp": [1.0, 1.0, 1.0],
               "max_rot_step_rad": 0.35, "max_step_m": 0.05, "min_score": 0.5, "mirror": False, "mode": "semantic",
               "mu": 1.0, "postures": {g: {"hand": hand, "meaning": meaning} for g, (meaning, hand) in POSTURES.items()}}
    metrics = {"counts/mapping_gesture_unknown": 0, "counts/total": 0, "coverage": 1.0, "duration_s": 10.532,
               "e2e_latency_ms": 19.0, "e2e_mean_mm": 0.29705932527932505, "hands_missed": 0, "latency_ms": 0.0,
               "track_mean_mm": 0.3125809144461257, "track_rms_mm": 0.5051928498241204, "warmup_s": 1.0}
    record = {"kind": "teleop", "task": "teleop", "experiment": scenario, "scenario": scenario, "pilot": pilot,
              "disturbance": {"dropouts": [], "jitter_s": 0.0, "noise_mm": 0.0, "swaps": []},
              "robot": "baxter_inspire", "mapping": mapping, "metrics": metrics,
              "benchmark": {"frame_rate": 30.0, "robot": "baxter_inspire", "timestep": 0.002, "warmup_s": 1.0},
              "summary": {"frames": 316, "seed": 0, "sim_seconds": 10.534, "task_details": {}, "wall_seconds": 0.774}}
    if scenario != "gestures":
        mapping["mode"] = "angles"
        return record
    scores = SCRIPTED_SCORES if pilot == "scripted" else CLOSED_LOOP_SCORES
    for g, (acc, cmd, act) in scores.items():
        metrics |= {f"gesture/{g}/accuracy": acc, f"gesture/{g}/posture_cmd_err_rad": cmd,
                    f"gesture/{g}/posture_err_rad": act}
    metrics |= {"gesture_segments": 7, "gesture_accuracy": 1.0, "posture_cmd_err_rad": 0.0,
                "posture_err_rad": 0.053933831841545495}
    if pilot == "closed_loop":
        metrics |= {"counts/mapping_gesture_unknown": 45, "counts/total": 45, "gesture_accuracy": 0.7142857142857143,
                    "posture_cmd_err_rad": 0.08564602993041653, "posture_err_rad": 0.13105415673864598,
                    "perception/gesture_accuracy": 0.7142857142857143,
                    "perception/gesture_prob_mean": 0.7936884221424444, "perception/hands_estimated": 630,
                    "perception/hands_missed": 0, "e2e_mean_mm": 0.2867437341351582,
                    "track_mean_mm": 0.30370521623575253}
        record |= {"perception": "gestures classified", "perception_network": "/tmp/cls_hc2/checkpoints/last.ckpt"}
    return record


ACC, CMD, ACT = "gesture accuracy %", "commanded posture error rad", "achieved posture error rad"


def test_teleop_gesture_runs_give_the_table_viii_gestures_row(tmp_path, capsys):
    runs = write_runs(tmp_path / "runs", {"fused": gesture_record(), "tg_scripted": teleop_record("scripted"),
                                          "tg_cl": teleop_record("closed_loop")})
    for name in ("tg_scripted", "tg_cl"):
        (runs[name] / "config.yaml").write_text(GESTURES_CONFIG)
    out = tmp_path / "out"
    assert report_main(["gestures", str(tmp_path / "runs"), "--out", str(out)]) == 0
    print((out / "gestures_teleop.md").read_text())  # shown with pytest -s
    assert "warning" not in capsys.readouterr().err  # nothing skipped: the teleop runs are used, not skipped
    assert (out / "gestures.md").exists() and (out / "gestures_teleop.tex").exists()
    assert any(n == "teleop runs of the gestures scenario: in gestures_teleop.md"
               for n in table_notes(out / "gestures.md"))

    df = shown(out / "gestures_teleop.md")
    s, c = "scripted", "closed_loop (cls_hc2)"
    assert df.columns.tolist() == ["source", "gesture", "meaning", f"{s}: {ACC}", f"{s}: {CMD}", f"{s}: {ACT}",
                                   f"{c}: {ACC}", f"{c}: {CMD}", f"{c}: {ACT}", "paper: detection mAP %",
                                   "paper: mean tracking error mm", "paper: delay s"]
    assert df.values.tolist() == [
        ["ours", "5", "relax", "100.0", "0.000", "0.000", "100.0", "0.000", "0.000", "", "", ""],
        ["ours", "C", "hold", "100.0", "0.000", "0.140", "50.0", "0.104", "0.164", "", "", ""],
        ["ours", "7", "pinch", "100.0", "0.000", "0.094", "100.0", "0.000", "0.073", "", "", ""],
        ["ours", "F", "nip1", "100.0", "0.000", "0.032", "0.0", "0.204", "0.252", "", "", ""],
        ["ours", "O", "nip2", "100.0", "0.000", "0.098", "100.0", "0.000", "0.070", "", "", ""],
        ["ours", "R", "buckle1", "100.0", "0.000", "0.000", "50.0", "0.292", "0.326", "", "", ""],
        ["ours", "D", "buckle2", "100.0", "0.000", "0.014", "100.0", "0.000", "0.033", "", "", ""],
        ["ours", "pooled", "all segments (7 per run)", "100.0", "0.000", "0.054", "71.4", "0.086", "0.131", "", "", ""],
        ["paper B Table VIII", "7 gestures", "Table II", "", "", "", "", "", "", "96.9", "9.3", "0.68"],
    ]
    notes = table_notes(out / "gestures_teleop.md")
    assert any("gives no per-gesture (nor pooled) gesture accuracy in teleoperation" in n for n in notes)
    assert any(n.startswith(f"scripted (`{runs['tg_scripted']}`): pilot scripted: the true gestures")
               and "robot baxter_inspire (arms left, right)" in n
               and "segment length 1.5 s per gesture, settle time 0.5 s (from config.yaml), gestures shown "
                   "5 C 7 F O R D" in n and "unknown-gesture frames (counts/mapping_gesture_unknown): 0" in n
               for n in notes)
    assert any(n.startswith(f"closed_loop (cls_hc2) (`{runs['tg_cl']}`): pilot closed loop")
               and "HandClasNet `/tmp/cls_hc2/checkpoints/last.ckpt` (its accuracy over the hand frames 71.4 %, "
                   "mean class probability 0.794, hands missed 0)" in n
               and "unknown-gesture frames (counts/mapping_gesture_unknown): 45" in n
               and "TCP vs command mean 0.30 mm, TCP vs pilot path mean 0.29 mm" in n for n in notes)
    assert any("the classifier's class set is larger than Table II's 7 gestures" in n for n in notes)
    assert not any(n.startswith("skipped") for n in notes)
    assert any(n.startswith("one run per column (n=1): no seed spread") for n in notes)
    csv = read(out / "gestures_teleop.csv").set_index("gesture")
    assert csv.loc["C", f"{s}: {ACT}"] == "0.139960646508873" and csv.loc["7 gestures", "paper: delay s"] == "0.68"


def test_teleop_runs_of_other_scenarios_are_skipped(tmp_path, capsys):
    runs = write_runs(tmp_path / "runs", {"circle": teleop_record(scenario="circle"), "tg": teleop_record(),
                                          "pose": pose_record()})
    out = tmp_path / "out"
    paths = gesture_tables(collect_runs([tmp_path / "runs"]), out)
    assert {p.name for p in paths} == {"gestures_teleop.md", "gestures_teleop.tex", "gestures_teleop.csv"}
    circle = runs["circle"] / "metrics.json"
    reason = "teleop run of scenario 'circle', not the gestures scenario (handkit-report teleop tabulates it)"
    assert f"warning: skipped {circle}: {reason}" in capsys.readouterr().err
    notes = table_notes(out / "gestures_teleop.md")
    assert any(n.startswith("skipped 2 of 3 metrics file(s): ") and f"`{circle}` ({reason})" in n for n in notes)
    assert shown(out / "gestures_teleop.md").columns[3] == f"scripted: {ACC}"

    with pytest.raises(ValueError, match=r"^gestures: no usable GestureTask run among the 1 metrics file\(s\) given "
                                         r"\(nor a teleop run of the gestures scenario\): .*'circle'"):
        gesture_tables(collect_runs([runs["circle"]]), tmp_path / "out2")
    assert not (tmp_path / "out2").exists()


def test_a_folder_of_only_teleop_gesture_runs(tmp_path):
    write_runs(tmp_path / "runs", {"a/tg_scripted": teleop_record(), "b/tg_scripted": teleop_record()})
    out = tmp_path / "out"
    assert report_main(["gestures", str(tmp_path / "runs"), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("gestures*")) == ["gestures_teleop.csv", "gestures_teleop.md",
                                                            "gestures_teleop.tex"]
    df = shown(out / "gestures_teleop.md")
    assert [c for c in df.columns if c.endswith(ACC)] == [f"scripted [a/tg_scripted]: {ACC}",
                                                         f"scripted [b/tg_scripted]: {ACC}"]
    notes = table_notes(out / "gestures_teleop.md")
    assert any(n.startswith("no usable GestureTask run among the given runs: the classification tables") for n in notes)
    assert any("segment length unknown per gesture, settle time unknown (unknown: not in the record and no "
               "config.yaml beside its metrics.json)" in n for n in notes)
