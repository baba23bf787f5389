"""The pilots of ``handkit-teleop``, registered by name (``pilot=<name>``, ``conf/teleop/pilot/``): each
turns the run config and its :class:`~handkit.teleop.session.Session` into the hand stream the loop
plays (one list of :class:`~handkit.capture.records.HandRecord` per control frame, disturbed as
``pilot.noise_mm`` / ``dropouts`` / ``swaps`` say) and, for the pilots that perceive, a perception
summary (else an empty dict).

    scripted     the scenario's path or keyframes drawn as hands (noise and jitter drawn in)
    recorded     a records stream (``handkit-capture``'s ``records.jsonl``) played by frame index
    dataset      a unified-format dataset's 3D hands as a stream
    capture      a source (video, images, webcam) run through the capture chain
    closed_loop  the scripted path rendered as RGB-D frames and estimated by the networks
                 (``scenario=gestures``: each hand's gesture classified by HandClasNet)

A new pilot: a function ``(cfg, session) -> (stream, perception)`` decorated with
``@register_pilot("name", kinds=...)`` and a ``conf/teleop/pilot/<name>.yaml`` with ``name: <name>``.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from handkit.capture.records import HandRecord, read_records, records_from_dataset
from handkit.teleop import closed_loop
from handkit.teleop.mapping import MappingConfig
from handkit.teleop.pilots import Dropout, gesture_pilot, keyframe_pilot, move_pilot, perturb_stream
from handkit.teleop.scenarios import TASKS
from handkit.teleop.scoring import check_scoreable
from handkit.teleop.session import Session

log = logging.getLogger(__name__)

Stream = list[list[HandRecord]]
PilotStream = Callable[[DictConfig, Session], tuple[Stream, dict[str, Any]]]

#: pilot name -> (its stream function, the scenario kinds it can draw)
PILOTS: dict[str, tuple[PilotStream, tuple[str, ...]]] = {}


def register_pilot(name: str, kinds: tuple[str, ...]) -> Callable[[PilotStream], PilotStream]:
    """Register a pilot's stream function under ``name``, for scenarios of ``kinds``
    (``move`` | ``task`` | ``gestures``)."""

    def add(fn: PilotStream) -> PilotStream:
        if name in PILOTS:
            raise ValueError(f"pilot {name!r} is registered twice")
        PILOTS[name] = (fn, kinds)
        return fn

    return add


def pilot_stream(cfg: DictConfig, session: Session) -> tuple[Stream, dict[str, Any]]:
    """The stream of ``cfg.pilot.name`` for ``cfg.scenario``, checked to be scoreable."""
    name, sc = cfg.pilot.name, cfg.scenario
    if name not in PILOTS:
        raise ValueError(f"pilot.name must be one of {sorted(PILOTS)}, got {name!r}")
    fn, kinds = PILOTS[name]
    if sc.kind not in kinds:
        drawn_by = sorted(n for n, (_, k) in PILOTS.items() if sc.kind in k)
        raise ValueError(f"scenario={sc.name} ({sc.kind}) is drawn by pilot={' | '.join(drawn_by)}, not pilot={name}")
    frames, perception = fn(cfg, session)
    if not frames:
        raise ValueError(f"pilot={name}: the stream holds no frame")
    check_scoreable(len(frames), float(cfg.benchmark.frame_rate), float(cfg.benchmark.warmup_s),
                    f"pilot={name}: the stream")
    return frames, perception


def dropouts_of(pilot: DictConfig) -> tuple[list[Dropout], list[tuple[float, float]]]:
    """``pilot.dropouts`` (list of Dropout fields) and ``pilot.swaps`` (list of [start_s, end_s])."""
    drops = []
    for k, d in enumerate(OmegaConf.to_container(pilot.dropouts, resolve=True)):
        try:
            drops.append(Dropout(**d))
        except TypeError as e:
            raise ValueError(f"pilot.dropouts[{k}]: {e}; expected keys start_s, end_s, kind, side") from e
    swaps = []
    for k, s in enumerate(OmegaConf.to_container(pilot.swaps, resolve=True)):
        if len(s) != 2 or not s[1] > s[0]:
            raise ValueError(f"pilot.swaps[{k}]: expected [start_s, end_s] with end_s > start_s, got {s}")
        swaps.append((float(s[0]), float(s[1])))
    return drops, swaps


def reference_kp(pilot: DictConfig) -> np.ndarray:
    """``pilot.reference_kp`` (a scalar or 3 per-axis gains) as an array: the position gain the scripted
    stream is drawn for."""
    value = pilot.reference_kp
    return np.asarray(OmegaConf.to_container(value) if OmegaConf.is_config(value) else value, dtype=np.float64)


def disturbed(frames: Stream, cfg: DictConfig) -> Stream:
    """A perceived or played stream with ``pilot.noise_mm``, ``dropouts`` and ``swaps`` applied."""
    drops, swaps = dropouts_of(cfg.pilot)
    return perturb_stream(frames, np.random.default_rng(cfg.seed), cfg.pilot.noise_mm, drops, swaps)


@register_pilot("scripted", kinds=("move", "task", "gestures"))
def scripted_stream(cfg: DictConfig, session: Session) -> tuple[Stream, dict[str, Any]]:
    """The scenario drawn as hands: gestures, a move path, or a task's keyframes."""
    p, sc, fps = cfg.pilot, cfg.scenario, float(cfg.benchmark.frame_rate)
    drops, swaps = dropouts_of(p)
    reference = dataclasses.replace(session.mapping, kp=reference_kp(p))
    if sc.kind == "gestures":
        return gesture_pilot(list(sc.gestures), sc.segment_s, reference, fps, p.noise_mm, p.jitter_s, drops,
                             swaps, cfg.seed), {}
    if sc.kind == "move":
        return move_pilot(sc.shape, reference, sc.duration_s, sc.radius_m, sc.period_s, p.gesture, fps,
                          p.noise_mm, p.jitter_s, drops, swaps, cfg.seed), {}
    keyframes = TASKS[sc.name].keyframes_for(session.robot, session.start)
    # the pilot's hands are drawn so that f4 (angles) reproduces the keyframes' hands; another
    # finger mode (vector) then maps the same human hands its own way
    drawn = dataclasses.replace(reference, mode="angles")
    return keyframe_pilot(keyframes, drawn, fps, p.noise_mm, p.jitter_s, drops, swaps, cfg.seed), {}


@register_pilot("recorded", kinds=("move", "task"))
def recorded_stream(cfg: DictConfig, session: Session) -> tuple[Stream, dict[str, Any]]:
    """``pilot.path``: a records stream played by frame index at the loop's rate."""
    _, frames = read_records(cfg.pilot.path, fps=float(cfg.benchmark.frame_rate))
    return disturbed(frames, cfg), {}


@register_pilot("dataset", kinds=("move", "task"))
def dataset_stream(cfg: DictConfig, session: Session) -> tuple[Stream, dict[str, Any]]:
    """``pilot.root``: one split / sequence of a unified-format dataset's hands."""
    from handkit.data.schema import read_dataset

    p = cfg.pilot
    frames = records_from_dataset(read_dataset(p.root), float(cfg.benchmark.frame_rate), p.split, p.sequence,
                                  p.unknown_side)
    return disturbed(frames, cfg), {}


@register_pilot("capture", kinds=("move", "task"))
def capture_stream(cfg: DictConfig, session: Session) -> tuple[Stream, dict[str, Any]]:
    """``pilot.source`` run through the capture chain, frame by frame, into a stream played by frame
    index at the loop's rate (a source of another rate is refused, as a recorded stream of another
    rate is), and the capture summary."""
    from handkit.capture.pipeline import open_capture_source, pipeline_from_settings

    settings, fps = OmegaConf.to_container(cfg.pilot, resolve=True), float(cfg.benchmark.frame_rate)
    source, frames, _ = open_capture_source(settings["source"], fps, settings["max_frames"])
    if abs(float(source.fps) - fps) > 1e-6 * fps:
        raise ValueError(f"pilot.source: {settings['source']} runs at {source.fps:g} frames/s but the loop plays "
                         f"at {fps:g} (benchmark.frame_rate); set benchmark.frame_rate={source.fps:g} or resample")
    pipeline = pipeline_from_settings(settings, fps)
    start = time.perf_counter()
    stream = [records for _, records, _ in pipeline.stream(frames)]
    summary = pipeline.summary(time.perf_counter() - start)
    seen = sum(summary["records"].values())
    log.info("pilot=capture: %d frames, %d hand records (left %d, right %d), %.1f frames/s", summary["frames"], seen,
             summary["records"]["left"], summary["records"]["right"], summary["fps"])
    return disturbed(stream, cfg), {
        "perception": "capture", "network": summary["backend"], "source": source.describe(),
        "errors": {"hands_estimated": seen, "capture_fps": summary["fps"],
                   **{f"capture_ms/{k}": v for k, v in summary["ms_per_frame"].items()}}}


@register_pilot("closed_loop", kinds=("move", "gestures"))
def closed_loop_stream(cfg: DictConfig, session: Session) -> tuple[Stream, dict[str, Any]]:
    """The scripted move path rendered as RGB-D frames and estimated by the pose network
    (``pilot.ckpt_path``; untrained when null) on rendered-mask or detector (``pilot.detector``) boxes;
    on ``scenario=gestures`` the gestures classified instead (:func:`classified_gesture_stream`)."""
    from handkit.capture.estimators import load_detector, load_estimator, untrained_estimator
    from handkit.inference import inference_path

    p, sc, fps = cfg.pilot, cfg.scenario, float(cfg.benchmark.frame_rate)
    reference = dataclasses.replace(session.mapping, kp=reference_kp(p))
    if sc.kind == "gestures":
        frames, perception = classified_gesture_stream(cfg, reference)
        return disturbed(frames, cfg), perception
    if p.get("classifier"):
        raise ValueError("pilot.classifier is used by scenario=gestures only; the move scenarios estimate poses")
    truth = move_pilot(sc.shape, reference, sc.duration_s, sc.radius_m, sc.period_s, p.gesture, fps)
    check_scoreable(len(truth), fps, float(cfg.benchmark.warmup_s), f"pilot={p.name}: scenario={sc.name}")
    execution = inference_path(p.precision, p.channels_last, "pilot")
    estimator = (load_estimator(p.ckpt_path, execution.precision, "pilot.ckpt_path", execution.channels_last)
                 if p.ckpt_path else untrained_estimator(cfg.seed))
    detector = (load_detector(p.detector, precision=execution.precision, channels_last=execution.channels_last)
                if p.detector else None)
    seq = closed_loop.render_sequence(truth, p.gesture, p.image_size, cfg.seed)
    frames, errors = closed_loop.perceive_sequence(seq, estimator, p.gesture, p.depth_window, p.depth_gap_mm,
                                                   detector=detector, wrist_from=p.wrist_from)
    return disturbed(frames, cfg), {
        "perception": "trained" if estimator.trained else "untrained", "network": estimator.source,
        "inference": str(estimator.inference), "boxes": detector.source if detector else "rendered masks",
        "errors": errors}


def classified_gesture_stream(cfg: DictConfig, reference: MappingConfig) -> tuple[Stream, dict[str, Any]]:
    """``pilot=closed_loop`` on ``scenario=gestures``: the gesture pilot rendered as RGB-D frames,
    each hand's gesture classified by HandClasNet (``pilot.classifier``), and the summary."""
    from handkit.capture.classifier import load_classifier
    from handkit.capture.estimators import load_detector
    from handkit.inference import inference_path

    p, sc, fps = cfg.pilot, cfg.scenario, float(cfg.benchmark.frame_rate)
    if not p.get("classifier"):
        raise ValueError("scenario=gestures with pilot=closed_loop needs pilot.classifier=<a HandClasNet checkpoint "
                         "or ONNX file> (handkit-train experiment=cls_handclasnet trains one)")
    execution = inference_path(p.precision, p.channels_last, "pilot")
    classifier = load_classifier(p.classifier, p.precision, p.channels_last, "pilot.classifier")
    missing = sorted(set(sc.gestures) - set(classifier.classes))
    if missing:
        raise ValueError(f"pilot.classifier={p.classifier}: its classes {list(classifier.classes)} lack the scenario's "
                         f"gestures {missing}; train it on a class set holding them (data.classes=table2 or synth_presets)")
    truth = gesture_pilot(list(sc.gestures), sc.segment_s, reference, fps)
    check_scoreable(len(truth), fps, float(cfg.benchmark.warmup_s), f"pilot={p.name}: scenario={sc.name}")
    detector = (load_detector(p.detector, precision=execution.precision, channels_last=execution.channels_last)
                if p.detector else None)
    seq = closed_loop.render_sequence(truth, None, p.image_size, cfg.seed)
    frames, summary = closed_loop.classify_sequence(seq, classifier, detector)
    return frames, {"perception": "gestures classified", "network": str(p.classifier),
                    "inference": "onnx" if classifier.source.endswith(".onnx") else str(classifier.inference),
                    "boxes": detector.source if detector else "rendered masks", "errors": summary}
