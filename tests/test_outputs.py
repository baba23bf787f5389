"""The output rules (handkit.outputs) as every writing command applies them: what may be replaced,
inputs never touched, nothing half-written left behind, normal permissions, bounded options."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from data_tools.cli import main as data_main
from handkit import outputs
from handkit.data.synth import generate_dataset
from handkit.outputs import MARKER, OutputError, atomic_output_dir
from handkit.reports.tables import write_table
from tests.convert.test_egodexter import make_egodexter


def _user_folder(path: Path) -> Path:
    path.mkdir(parents=True)
    (path / "thesis.tex").write_text("my unrelated work")
    return path


def _siblings(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(f".{path.name}."))


# ------------------------------------------------------------------ folder outputs
def test_synth_refuses_a_folder_of_user_files_and_force_replaces_it(tmp_path, capsys):
    out = _user_folder(tmp_path / "mine")
    assert data_main(["synth", "--out", str(out), "--n", "2", "--size", "32"]) == 2
    err = capsys.readouterr().out
    assert "no handkit tool wrote" in err and "--force" in err
    assert (out / "thesis.tex").read_text() == "my unrelated work"
    assert data_main(["synth", "--out", str(out), "--n", "2", "--size", "32", "--force"]) == 0
    assert not (out / "thesis.tex").exists() and (out / "manifest.json").is_file()


def test_synth_refuses_a_regular_file_even_with_force(tmp_path, capsys):
    out = tmp_path / "notes.txt"
    out.write_text("keep me")
    for extra in ([], ["--force"]):
        assert data_main(["synth", "--out", str(out), "--n", "2", "--size", "32", *extra]) == 2
        assert out.read_text() == "keep me"
    assert "not a folder" in capsys.readouterr().out


def test_own_outputs_are_replaced_without_force(tmp_path):
    out = generate_dataset(tmp_path / "d", 2, image_size=32, progress=False)
    assert (out / MARKER).is_file()
    generate_dataset(out, 3, image_size=32, progress=False)  # rerun over its own output
    (out / MARKER).unlink()  # a dataset written before the marker existed: its manifest identifies it
    generate_dataset(out, 2, image_size=32, progress=False)
    empty = tmp_path / "empty"
    empty.mkdir()
    generate_dataset(empty, 2, image_size=32, progress=False)


@pytest.mark.parametrize("where", ["same", "inside", "parent"])
def test_convert_never_writes_over_into_or_around_its_source(tmp_path, capsys, where):
    src = make_egodexter(tmp_path / "raw" / "EgoDexter")
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    out = {"same": src, "inside": src / "unified", "parent": src.parent}[where]
    for extra in ([], ["--force"]):  # --force never lifts the input rule
        assert data_main(["convert", "egodexter", "--src", str(src), "--out", str(out), *extra]) == 2
    assert "input" in capsys.readouterr().out
    assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before


def test_failed_write_leaves_nothing_and_keeps_the_old_output(tmp_path, monkeypatch):
    out = generate_dataset(tmp_path / "d", 2, image_size=32, progress=False)
    manifest = (out / "manifest.json").read_text()
    with pytest.raises(RuntimeError), atomic_output_dir(out, "test"):
        raise RuntimeError("crash mid-way")
    assert _siblings(out) == [] and (out / "manifest.json").read_text() == manifest

    real_rename = Path.rename

    def failing_rename(self, target):  # the final tmp -> out rename fails (e.g. disk full, EXDEV)
        if ".tmp-" in self.name:
            raise OSError("rename failed")
        return real_rename(self, target)

    monkeypatch.setattr(Path, "rename", failing_rename)
    with pytest.raises(OSError, match="rename failed"), atomic_output_dir(out, "test") as tmp:
        (tmp / "manifest.json").write_text("{}")
    assert _siblings(out) == [] and (out / "manifest.json").read_text() == manifest


def test_sigterm_removes_the_temporary_folder(tmp_path):
    out = tmp_path / "big"
    cmd = [sys.executable, "-m", "data_tools.cli", "synth", "--out", str(out), "--n", "5000", "--size", "64"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not list(tmp_path.glob(".big.tmp-*/images/000001.png")):
        assert proc.poll() is None and time.monotonic() < deadline, "synth did not start writing"
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []


def test_new_datasets_get_the_umask_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        out = generate_dataset(tmp_path / "d", 2, image_size=32, progress=False)
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o755


def test_unwritable_output_location_is_a_named_error(tmp_path, monkeypatch, capsys):
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(outputs.tempfile, "mkdtemp", refuse)  # as root, chmod cannot make a folder read-only
    assert data_main(["synth", "--out", str(tmp_path / "ro" / "d"), "--n", "2", "--size", "32"]) == 2
    assert "cannot create the output" in capsys.readouterr().out


# ------------------------------------------------------------------ file outputs
def test_file_outputs_overwrite_only_their_own_files(tmp_path, capsys, synth_crops):
    df = pd.DataFrame({"a": [1.0]})
    reports = tmp_path / "reports"
    write_table(df, reports, "t", "title", [])
    write_table(df, reports, "t", "title", [])  # its own files: fine
    (reports / "u.md").write_text("a user's file")
    with pytest.raises(OutputError, match="--force"):
        write_table(df, reports, "u", "title", [])
    assert (reports / "u.md").read_text() == "a user's file"
    write_table(df, reports, "u", "title", [], force=True)
    assert json.loads((reports / outputs.LEDGER).read_text()).keys() >= {"t.md", "t.csv", "u.md"}

    user = tmp_path / "labels.json"
    user.write_text("{}")
    assert data_main(["export-coco", str(synth_crops), "--out", str(user)]) == 2
    assert user.read_text() == "{}"
    assert data_main(["export-coco", str(synth_crops), "--out", str(synth_crops / "coco.json")]) == 2
    assert not (synth_crops / "coco.json").exists()
    assert data_main(["preview", str(synth_crops), "--out", str(synth_crops / "grid.png")]) == 2
    assert "inside the input" in capsys.readouterr().out


# ------------------------------------------------------------------ bounded options
@pytest.mark.parametrize("args, message", [
    (["synth", "--n", "2", "--max-tilt", "nan"], "max_tilt_deg"),
    (["synth", "--n", "0"], "n (number of samples)"),
    (["synth", "--n", "2", "--size", "100000"], "image_size"),
])
def test_synth_options_are_bounded(tmp_path, capsys, args, message):
    assert data_main([*args, "--out", str(tmp_path / "d")]) == 2
    assert message in capsys.readouterr().out and not (tmp_path / "d").exists()


@pytest.mark.parametrize("size", ["-1", "0"])
def test_convert_shard_size_is_bounded(tmp_path, capsys, size):
    src = make_egodexter(tmp_path / "EgoDexter")
    assert data_main(["convert", "egodexter", "--src", str(src), "--out", str(tmp_path / "u"), "--shard-size", size]) == 2
    assert "shard_size" in capsys.readouterr().out and not (tmp_path / "u").exists()


def test_a_conversion_that_writes_nothing_is_an_error(tmp_path, capsys):
    src = make_egodexter(tmp_path / "EgoDexter")
    for ann in src.rglob("annotation.txt_3D.txt"):  # every record is bad, and skipped
        ann.write_text("\n".join("1, 2, abc; 1, 1, 1; 2, 2, 2; 3, 3, 3; 4, 4, 4;" for _ in ann.read_text().splitlines()))
    args = ["convert", "egodexter", "--src", str(src), "--out", str(tmp_path / "u"), "--on-error", "skip"]
    assert data_main(args) == 2
    out = capsys.readouterr().out
    assert "wrote no record (4 listed, 4 skipped" in out and "annotation.txt_3D.txt" in out
    assert not (tmp_path / "u").exists() and list(tmp_path.glob(".u*")) == []
    assert data_main([*args, "--allow-empty"]) == 0
    assert (tmp_path / "u" / "errors.csv").read_text().count("\n") == 1 + 4


@pytest.mark.parametrize("args, message", [
    (["--n", "0"], "--n"),
    (["--out-name", "grid.xyz"], "unknown image extension"),
])
def test_preview_options_are_checked(tmp_path, capsys, synth_crops, args, message):
    name = args[1] if args[0] == "--out-name" else "grid.png"
    rest = [] if args[0] == "--out-name" else args
    assert data_main(["preview", str(synth_crops), "--out", str(tmp_path / name), *rest]) == 2
    assert message in capsys.readouterr().out and not (tmp_path / name).exists()


# ------------------------------------------------------------------ run folders of the Hydra apps
def test_train_and_eval_refuse_a_run_folder_of_user_files(tmp_path):
    from handkit.cli.eval import evaluate
    from handkit.cli.train import train
    from tests.conftest import compose_config

    run = _user_folder(tmp_path / "run")
    (run / ".hydra").mkdir()  # what Hydra itself writes first is fine
    (run / "train.log").write_text("")
    with pytest.raises(OutputError, match="thesis.tex"):
        train(compose_config("train", ["preset=cpu"], run))
    ckpt = tmp_path / "fake.ckpt"
    ckpt.write_bytes(b"")
    with pytest.raises(OutputError, match="thesis.tex"):
        evaluate(compose_config("eval", [f"ckpt_path={ckpt}"], run))
    assert sorted(p.name for p in run.iterdir()) == [".hydra", "thesis.tex", "train.log"]


def test_unreadable_dataset_files_are_named(tmp_path, capsys):
    from handkit.data.schema import read_dataset

    out = generate_dataset(tmp_path / "d", 2, image_size=32, progress=False)
    (out / "samples.parquet").write_bytes(b"PAR1 truncated")
    with pytest.raises(ValueError, match="samples.parquet: unreadable Parquet"):
        read_dataset(out)
    (out / "manifest.json").write_bytes(b'{"dataset": "caf\xe9"}')  # Latin-1, not UTF-8
    with pytest.raises(ValueError, match="manifest.json: not UTF-8"):
        read_dataset(out)
    assert data_main(["stats", str(out)]) == 2
    assert "manifest.json: not UTF-8" in capsys.readouterr().out


def test_metrics_files_and_record_streams_get_the_umask_permissions(tmp_path):
    from handkit.capture.records import write_records
    from handkit.metrics.record import write_metrics

    old = os.umask(0o022)
    try:
        paths = [write_metrics(tmp_path, {"metrics": {}}), write_records(tmp_path / "s.jsonl", [])]
    finally:
        os.umask(old)
    assert [p.stat().st_mode & 0o777 for p in paths] == [0o644, 0o644]
