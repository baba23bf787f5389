"""A detector trained on RGB-D early fusion is run on the input it was trained on: the fusion of its
run config (or its ONNX metadata) is applied to each frame exactly as the detection DataModule
does for evaluation, and a frame without depth is refused by name; an ONNX graph lacking the
metadata, or contradicting a setting the caller fixes, is refused by name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from omegaconf import OmegaConf

from handkit.capture.estimators import load_detector
from handkit.cli.export import main as export_main
from handkit.config import compose_config
from handkit.data.datamodule import load_rgb
from handkit.data.depth import load_depth_mm
from handkit.data.detection_datamodule import DetectionDataset
from handkit.data.fusion import RGBDFusion
from handkit.data.schema import read_dataset
from handkit.export import export_onnx
from handkit.models import create_model

FUSED = {"input_size": 128, "fusion": "fusion3", "d_min": 300.0, "d_max": 1500.0, "invalid_depth": "near"}


def _run(root: Path, data: dict) -> tuple[Path, torch.nn.Module]:
    """A det_fusion (HandDetNet, CPU preset) run folder with untrained weights and ``data`` config."""
    cfg = OmegaConf.to_container(compose_config("train", ["experiment=det_fusion", "preset=cpu"]).model, resolve=True)
    torch.manual_seed(0)
    net = create_model(**{k: v for k, v in cfg.items() if k != "_target_"}).eval()
    (root / "checkpoints").mkdir(parents=True)
    OmegaConf.save({"model": cfg, "data": data}, root / "config.yaml")
    torch.save({"state_dict": {f"model.{k}": v for k, v in net.state_dict().items()}}, root / "checkpoints" / "last.ckpt")
    return root / "checkpoints" / "last.ckpt", net


@pytest.fixture(scope="module")
def fused_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("fused") / "run", FUSED)


def _frame(synth_scenes: Path, row: int = 0) -> tuple[np.ndarray, np.ndarray]:
    ds = read_dataset(synth_scenes)
    s = ds.samples.slice(row, 1).to_pylist()[0]
    return load_rgb(ds.resolve(s["image_path"])), load_depth_mm(ds.resolve(s["depth_path"]), s["depth_encoding"])


def test_run_config_fusion_is_applied_as_in_training(fused_run, synth_scenes):
    ckpt, _ = fused_run
    detector = load_detector(ckpt, score_threshold=0.0)
    assert detector.fusion == RGBDFusion("fusion3", 300.0, 1500.0, "near")
    seen = []
    run = detector._run
    detector._run = lambda x: (seen.append(x), run(x))[1]
    rgb, depth = _frame(synth_scenes)
    _, scores, _ = detector.detect(rgb, depth)
    ds = read_dataset(synth_scenes)
    split = ds.samples.column("split")[0].as_py()
    item = DetectionDataset(ds, split, 128, detector.fusion, "hand", 4, augment=None)[0]
    np.testing.assert_array_equal(seen[0][0], item["image"].numpy())  # the exact training input
    # depth changes what the fused detector sees (and so its scores); a frame without depth is refused
    _, other, _ = detector.detect(rgb, np.where(depth > 0, depth + 400, 0).astype(depth.dtype))
    assert not np.allclose(np.sort(scores), np.sort(other))
    with pytest.raises(ValueError, match=r"fusion3.*data\.fusion.*needs the frame's depth"):
        detector.detect(rgb)
    with pytest.raises(ValueError, match="does not match rgb"):
        detector.detect(rgb, depth[:-1])


def test_rgb_run_ignores_depth_and_old_runs_read_as_rgb(tmp_path, synth_scenes):
    ckpt, _ = _run(tmp_path / "rgb", {"input_size": 128})  # no data.fusion: trained on RGB
    detector = load_detector(ckpt, score_threshold=0.0)
    assert detector.fusion == RGBDFusion()
    rgb, depth = _frame(synth_scenes)
    a, b = detector.detect(rgb), detector.detect(rgb, depth)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_bad_fusion_settings_name_the_file_and_field(tmp_path):
    ckpt, _ = _run(tmp_path / "bad", {**FUSED, "d_min": "near"})
    with pytest.raises(ValueError, match=r"config\.yaml.*data\.d_min must be a number"):
        load_detector(ckpt)
    ckpt, _ = _run(tmp_path / "mode", {**FUSED, "fusion": "fusion9"})
    with pytest.raises(ValueError, match=r"config\.yaml.*data\.fusion.*fusion9"):
        load_detector(ckpt)


def test_onnx_export_carries_the_fusion(fused_run, synth_scenes, tmp_path):
    ckpt, net = fused_run
    out = tmp_path / "det.onnx"
    assert export_main([f"ckpt_path={ckpt}", "--out", str(out), "--k", "10"]) == 0
    meta = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    assert {k: meta[k] for k in FUSED if k != "input_size"} == {"fusion": "fusion3", "d_min": "300.0",
                                                                "d_max": "1500.0", "invalid_depth": "near"}
    rgb, depth = _frame(synth_scenes, 1)
    onnx_det, torch_det = load_detector(out, score_threshold=0.0), load_detector(ckpt, score_threshold=0.0)
    assert onnx_det.fusion == torch_det.fusion
    (b1, s1, _), (b2, s2, _) = onnx_det.detect(rgb, depth), torch_det.detect(rgb, depth)
    np.testing.assert_allclose(s1, s2, atol=1e-4)
    np.testing.assert_allclose(b1, b2, atol=1e-2)
    with pytest.raises(ValueError, match="needs the frame's depth"):
        onnx_det.detect(rgb)
    # settings the caller fixes must agree with the metadata
    with pytest.raises(ValueError, match=r"det\.onnx: metadata fusion='fusion3' contradicts the configured fusion='rgb'"):
        load_detector(out, expect={"fusion": "rgb"})
    assert load_detector(out, expect={"fusion": "fusion3", "d_min": 300}).fusion == torch_det.fusion
    # export_onnx without fusion writes an RGB detector; a graph without handkit metadata, or
    # lacking one fusion key, is refused by name
    plain = export_onnx(net, tmp_path / "plain.onnx", 128, k=10)
    assert load_detector(plain).fusion == RGBDFusion()
    for key, message in (("handkit_onnx_version", "has no handkit metadata"), ("d_max", "metadata lacks 'd_max'")):
        model = onnx.load(str(plain))
        kept = [p for p in model.metadata_props if p.key != key]
        del model.metadata_props[:]
        model.metadata_props.extend(kept)
        onnx.save(model, str(tmp_path / "old.onnx"))
        with pytest.raises(ValueError, match=rf"^detector: .*old\.onnx.*{message}"):
            load_detector(tmp_path / "old.onnx")
