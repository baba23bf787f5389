"""The wheel is a working install: built from a copy of the sources, installed into a fresh virtual
environment outside the repository (dependencies taken from the test environment, no network), and
its entry points run from a folder that is not the checkout — configs come from the package."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "setup.py", "README.md", "conf", "handkit", "data_tools")


def run(cmd: list[str], cwd: Path, env: dict[str, str]) -> str:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
    return proc.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """bin/ of a fresh venv holding only the built wheel (+ a .pth to the test env's dependencies)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCES:
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy2)(
            ROOT / name, src / name, **({"ignore": shutil.ignore_patterns("__pycache__")} if (ROOT / name).is_dir() else {}))
    env = {k: v for k, v in os.environ.items() if k not in ("HANDKIT_CONF", "PYTHONPATH")}
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp / "dist"), "."],
        src, env)
    wheel = next((tmp / "dist").glob("handkit-*.whl"))
    venv = tmp / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp, env)
    purelib = run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                  tmp, env).strip()
    (Path(purelib) / "handkit_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "--no-deps", "--no-index",
         "-q", str(wheel)], tmp, env)
    return venv / "bin"


@pytest.mark.slow  # about a minute (a wheel build and four app starts): .ci/run runs it after the default suite
def test_the_wheel_carries_conf_and_its_apps_run_outside_the_checkout(installed, tmp_path, synth_crops):
    env = {k: v for k, v in os.environ.items() if k not in ("HANDKIT_CONF", "PYTHONPATH")}
    where = run([str(installed / "python"), "-c", ("import handkit, handkit.config as c; print(handkit.__file__); "
                 "print(c.CONF_DIR)")], tmp_path, env).split()
    assert all(str(installed.parent) in w for w in where), where  # the installed package and its own conf/
    job = run([str(installed / "handkit-train"), "experiment=pose3d_baseline", "--cfg", "job"], tmp_path, env)
    assert "pose3dnet" in job and "cascade: false" in job
    tiny = ["preset=cpu", "data.input_size=32", "data.batch_size=4", "model.channels=8", "model.part_channels=8",
            "model.fc_hidden=16", "model.hourglass_depth=2", "logger=csv", "~callbacks.progress",
            "trainer.max_steps=3", "trainer.val_check_interval=3", f"data.root={synth_crops}"]
    run([str(installed / "handkit-train"), "experiment=pose3d_full", *tiny, "hydra.run.dir=train"], tmp_path, env)
    trained = json.loads((tmp_path / "train" / "metrics.json").read_text())
    assert trained["summary"]["global_step"] == 3
    run([str(installed / "handkit-eval"), "ckpt_path=train/checkpoints/last.ckpt", "hydra.run.dir=eval"], tmp_path, env)
    assert "auc_20_50" in json.loads((tmp_path / "eval" / "metrics.json").read_text())["metrics"]["test"]
    run([str(installed / "handkit-teleop"), "scenario.duration_s=2", "hydra.run.dir=teleop"], tmp_path, env)
    assert "track_mean_mm" in json.loads((tmp_path / "teleop" / "metrics.json").read_text())["metrics"]
