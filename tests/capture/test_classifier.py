"""HandClasNet at inference: its ONNX export matches PyTorch (two streams and one), GestureClassifier
gives the same probabilities from a checkpoint and from its export on an RGB-D frame, a depth
stream without depth is refused, and the capture backends label each hand with a gesture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from handkit.capture.backends import create_backend
from handkit.capture.backends.mediapipe_hands import INSTALL_HINT, mediapipe_available
from handkit.capture.classifier import load_classifier
from handkit.capture.estimators import UNTRAINED_SIZES
from handkit.capture.pipeline import CapturePipeline
from handkit.capture.tracking import HandTracker
from handkit.capture.types import Frame
from handkit.cli.export import main as export_main
from handkit.config import compose_config
from handkit.data.synth import render_sample
from handkit.export import CLASSIFIER_INPUTS, ClassifierOutputs, export_classifier_onnx, export_onnx
from handkit.hand.gestures import class_set
from handkit.models import create_model
from handkit.onnx_metadata import read_metadata

CLASSES = class_set("table2").labels  # 7 classes
SIZE = 64
STREAMS = [("rgb", "depth"), ("rgb",), ("depth",)]


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Tiny graphs run fastest on one thread (two threads thrash when the cores are shared)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny(streams: tuple[str, ...], seed: int = 0) -> nn.Module:
    """A TinyNet-E HandClasNet (64 px, 7 classes) whose outputs depend on its input: timm zero-inits
    the last BatchNorm of each block, which makes a fresh network's output constant; here the BN
    gains are random, the running statistics those of one random batch, and each stream's
    classifier is scaled to logits of standard deviation 2 on that batch."""
    torch.manual_seed(seed)
    model = create_model("handclasnet", num_classes=len(CLASSES), streams=streams, backbone="tinynet_e",
                         input_size=SIZE)
    g = torch.Generator().manual_seed(seed)
    batch = {"rgb": torch.randn(16, 3, SIZE, SIZE, generator=g), "depth": torch.randn(16, 1, SIZE, SIZE, generator=g)}
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.weight.uniform_(0.5, 1.5, generator=g)
                m.momentum = None  # running statistics = the batch's
        model.train()(batch)
        for s, logits in model.eval()(batch)["logits"].items():
            model.nets[s].classifier.weight.mul_(2.0 / logits.std())
            model.nets[s].classifier.bias.mul_(2.0 / logits.std())
    return model


def session(path: Path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("streams", STREAMS, ids="+".join)
def test_onnx_runtime_matches_pytorch(tmp_path, streams):
    model = tiny(streams).train()
    path = export_classifier_onnx(model, tmp_path / "cls.onnx", CLASSES, margin_px=5.0, gate_mm=200.0)
    assert model.training  # the caller's mode is restored
    model.eval()
    sess = session(path)
    assert [i.name for i in sess.get_inputs()] == list(streams)
    names = [o.name for o in sess.get_outputs()]
    assert names == ["log_prob", *(f"logits_{s}" for s in streams)]
    wrapper = ClassifierOutputs(model)
    g = torch.Generator().manual_seed(1)
    for batch in (1, 3):  # exported at batch 1
        x = {"rgb": torch.randn(batch, 3, SIZE, SIZE, generator=g), "depth": torch.randn(batch, 1, SIZE, SIZE, generator=g)}
        got = dict(zip(names, sess.run(None, {s: x[s].numpy() for s in streams})))
        with torch.no_grad():
            ref = dict(zip(wrapper.output_names, wrapper(*(x[s] for s in streams))))
        assert got["log_prob"].shape == (batch, len(CLASSES))
        assert np.ptp(ref["log_prob"].numpy(), axis=1).min() > 1.0  # far from uniform: the comparison bites
        for name in names:
            assert np.allclose(got[name], ref[name].numpy(), atol=1e-4), name
    meta = read_metadata(sess, path, "gesture", "classifier", expect={"margin_px": 5.0, "gate_mm": 200.0})
    assert meta.names("classes") == CLASSES == ("5", "C", "7", "F", "O", "R", "D") and meta.input_size == (SIZE, SIZE)
    assert meta.inputs == {s: CLASSIFIER_INPUTS[s] for s in streams} and meta.outputs == tuple(names)


def test_export_refuses_another_input_size_and_detector_options(tmp_path):
    model = tiny(("rgb",))
    with pytest.raises(ValueError, match="trained on"):
        export_classifier_onnx(model, tmp_path / "cls.onnx", CLASSES, 5.0, 200.0, input_size=96)
    with pytest.raises(TypeError, match="export_classifier_onnx"):
        export_onnx(model, tmp_path / "cls.onnx", SIZE)
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A CPU-preset HandClasNet run on the 7-class set (config.yaml + checkpoints/last.ckpt, tiny()
    weights) and its handkit-export graph beside the checkpoint (last.onnx)."""
    root = tmp_path_factory.mktemp("cls_run")
    cfg = compose_config("train", ["experiment=cls_handclasnet", "preset=cpu", "data.classes=table2"])
    model_cfg, data_cfg = (OmegaConf.to_container(c, resolve=True) for c in (cfg.model, cfg.data))
    assert model_cfg["backbone"] == "tinynet_e" and model_cfg["input_size"] == SIZE and model_cfg["num_classes"] == 7
    (root / "checkpoints").mkdir()
    OmegaConf.save({"model": model_cfg, "data": data_cfg}, root / "config.yaml")
    ckpt = root / "checkpoints" / "last.ckpt"
    state = tiny(tuple(model_cfg["streams"])).state_dict()
    torch.save({"state_dict": {f"model.{k}": v for k, v in state.items()}, "epoch": 1}, ckpt)
    assert export_main([f"ckpt_path={ckpt}"]) == 0
    return ckpt


def test_cli_refuses_another_input_size_saying_why(run, capsys):
    with pytest.raises(SystemExit):
        export_main([f"ckpt_path={run}", "--input-size", "96", "--out", str(run.parent / "other.onnx")])
    assert "trained on (data.input_size)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        export_main([f"ckpt_path={run}", "--k", "5", "--out", str(run.parent / "other.onnx")])
    assert not (run.parent / "other.onnx").exists()


def rgbd_frame(index: int = 0, name: str = "synth#0") -> tuple[Frame, np.ndarray]:
    """A rendered 128 px gesture crop with its depth (mm) as a capture frame, and a (2, 4) box list:
    the hand's box and a smaller box inside it."""
    _, r = render_sample(0, index, "gestures", 128)
    box = r.hands[0].box
    centre, half = (box[:2] + box[2:]) / 2, (box[2:] - box[:2]) / 4
    return Frame(index, 0.0, r.rgb, r.depth, r.K, name), np.stack([box, np.concatenate([centre - half, centre + half])])


def test_checkpoint_and_onnx_classifiers_agree_on_an_rgbd_frame(run):
    torch_cls = load_classifier(run)
    onnx_cls = load_classifier(run.with_suffix(".onnx"))
    for c in (torch_cls, onnx_cls):
        assert (c.classes, c.input_size, c.margin_px, c.gate_mm, c.streams) == (CLASSES, 64, 5.0, 200.0,
                                                                               ("rgb", "depth"))
    frame, boxes = rgbd_frame()
    prob = torch_cls.classify(frame.rgb, frame.depth, boxes)
    assert prob.shape == (2, len(CLASSES)) and np.allclose(prob.sum(1), 1.0, atol=1e-9)
    assert prob.max() > 2 / len(CLASSES)  # not uniform
    assert np.allclose(onnx_cls.classify(frame.rgb, frame.depth, boxes), prob, atol=1e-5)
    # the N crops go in one batch: each row equals its hand classified alone
    assert np.allclose(torch_cls.classify(frame.rgb, frame.depth, boxes[1:]), prob[1:], atol=1e-5)
    assert torch_cls.classify(frame.rgb, frame.depth, np.zeros((0, 4))).shape == (0, len(CLASSES))
    labels = onnx_cls.label(frame, boxes)
    assert [g for g, _ in labels] == [CLASSES[k] for k in prob.argmax(1)]
    assert np.allclose([p for _, p in labels], prob.max(1), atol=1e-5)
    outside = np.array([[-40.0, -40.0, -20.0, -20.0], [30.0, 30.0, 30.0, 60.0]])  # no pixel / no width
    assert onnx_cls.label(frame, np.concatenate([outside, boxes[:1]]))[:2] == [(None, None), (None, None)]


def test_a_depth_stream_without_depth_is_refused(run):
    classifier = load_classifier(run.with_suffix(".onnx"))
    frame, boxes = rgbd_frame()
    with pytest.raises(ValueError, match="depth stream but the frame has no depth"):
        classifier.classify(frame.rgb, None, boxes)
    with pytest.raises(ValueError, match=r"webcam#3: the source gives no depth"):
        classifier.label(Frame(3, 0.1, frame.rgb, name="webcam#3"), boxes)


@pytest.fixture(scope="module")
def nets(tmp_path_factory) -> dict[str, Path]:
    """Untrained two-class CenterNet (64 px) and CPU-preset 3DHandPoseNet run checkpoints."""
    root = tmp_path_factory.mktemp("nets")
    torch.manual_seed(0)
    runs = {"detector": ({"name": "centernet", "num_classes": 2, "width": 0.25, "head_channels": 16, "input_size": 64},
                         {"input_size": 64}),
            "pose": ({"name": "pose3dnet", **UNTRAINED_SIZES},
                     {"input_size": 64, "crop_enlarge": 1.2, "scale_bone": "middle_mcp_pip", "canonical_side": "right"})}
    out = {}
    for key, (model_cfg, data_cfg) in runs.items():
        (root / key / "checkpoints").mkdir(parents=True)
        OmegaConf.save({"model": {"_target_": "handkit.models.create_model", **model_cfg}, "data": data_cfg},
                       root / key / "config.yaml")
        state = create_model(**model_cfg).state_dict()
        out[key] = root / key / "checkpoints" / "last.ckpt"
        torch.save({"state_dict": {f"model.{k}": v for k, v in state.items()}}, out[key])
    return out


@pytest.mark.parametrize("kind", ["ckpt", "onnx"])
def test_handkit_backend_labels_each_hand_with_a_gesture(nets, run, kind):
    classifier = run if kind == "ckpt" else run.with_suffix(".onnx")
    backend = create_backend("handkit", detector=str(nets["detector"]), pose=str(nets["pose"]),
                             classifier=str(classifier), score_threshold=0.0, max_hands=2)
    assert f"classifier={classifier.name}" in backend.name
    frame, _ = rgbd_frame()
    dets = backend.detect(frame)
    assert len(dets) == 2  # no threshold: the untrained detector's two best peaks
    reference = load_classifier(run).classify(frame.rgb, frame.depth, np.stack([d.box for d in dets]))
    for det, p in zip(dets, reference):
        assert det.gesture == CLASSES[p.argmax()] and det.gesture_prob == pytest.approx(p.max(), abs=1e-5)
    records, _ = CapturePipeline(backend, HandTracker(min_hits=1), None, fps=30.0).process(frame)
    assert records and all(r.gesture in CLASSES and 0.0 < r.gesture_prob <= 1.0 for r in records)
    with pytest.raises(ValueError, match=r"clip\.mp4#0: the source gives no depth.*depth stream"):
        backend.detect(Frame(0, 0.0, frame.rgb, name="clip.mp4#0"))


@pytest.mark.skipif(not mediapipe_available(), reason=f"MediaPipe is not installed: {INSTALL_HINT}")
def test_mediapipe_backend_labels_each_hand_with_a_gesture(run):
    _, r = render_sample(0, 8, "crops", 256, max_tilt_deg=40)  # a crop MediaPipe finds (test_mediapipe_backend)
    frame = Frame(0, 0.0, r.rgb, r.depth, r.K, "synth0#8")
    backend = create_backend("mediapipe", static_image_mode=True, classifier=str(run.with_suffix(".onnx")))
    try:
        dets = backend.detect(frame)
        assert len(dets) == 1
        expected = load_classifier(run).classify(frame.rgb, frame.depth, dets[0].box[None])[0]
        assert dets[0].gesture == CLASSES[expected.argmax()]
        assert dets[0].gesture_prob == pytest.approx(expected.max(), abs=1e-5)
    finally:
        backend.close()
