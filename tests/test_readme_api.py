"""The README's "Python API" block runs as written, against a tiny training run and dataset laid out
where ``make demo`` puts them."""

from __future__ import annotations

import math
import re
from pathlib import Path

from handkit.cli.train import train
from tests.conftest import compose_config

README = Path(__file__).resolve().parents[1] / "README.md"
TINY = ["preset=cpu", "data.input_size=32", "data.batch_size=4", "model.channels=8", "model.part_channels=8",
        "model.fc_hidden=16", "model.hourglass_depth=2", "logger=csv", "trainer.max_steps=2",
        "trainer.val_check_interval=2", "~callbacks.progress", "test_after_fit=false"]


def api_blocks() -> list[str]:
    """The ```python blocks of the README section headed "Python API"."""
    text = README.read_text()
    start = text.index("### Python API")
    heading = re.compile(r"^#{1,3} ", flags=re.MULTILINE)  # the next heading (code comments are indented or in fences)
    section = text[start:]
    nxt = [m.start() for m in heading.finditer(section) if m.start() > 0 and not _in_fence(section, m.start())]
    return re.findall(r"```python\n(.*?)```", section[: nxt[0] if nxt else None], flags=re.DOTALL)


def _in_fence(text: str, pos: int) -> bool:
    return text.count("```", 0, pos) % 2 == 1


def test_readme_python_api_runs(tmp_path, synth_crops, monkeypatch, capsys):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "synth_crops_128_n3000_s0_tilt40").symlink_to(synth_crops)
    run = tmp_path / "runs" / "demo_pose3d" / "3_pose3d_full"
    train(compose_config("train", ["experiment=pose3d_full", f"data.root={synth_crops}", *TINY], run))
    blocks = api_blocks()
    assert blocks, "README has no python block under 'Python API'"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(README), "exec"), namespace)  # noqa: S102 - the README's own code
    metrics = namespace["metrics"]
    assert metrics["num_samples"] == len(namespace["test"]) > 0
    assert math.isfinite(metrics["mean_epe_mm"]) and 0.0 <= metrics["auc_20_50"] <= 1.0
    assert "mean EPE" in capsys.readouterr().out
