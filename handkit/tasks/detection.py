"""Hand detection task: trains CenterNet / HandDetNet / DuHandLocNet and scores COCO AP per side (SPEC §2)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from handkit.checks import check_number
from handkit.codecs.centernet import RADIUS_RULES, encode_centernet_targets
from handkit.codecs.heatmap import encode_heatmaps
from handkit.data.transforms import IMAGENET_MEAN, IMAGENET_STD, warp_boxes
from handkit.losses import detection_total_loss
from handkit.metrics.detection import DetectionEvaluator
from handkit.tasks.base import HandTask
from handkit.tasks.gather import SampleStore
from handkit.viz import draw_detections, grid

#: test images drawn into ``detections_test.png`` (the detections-with-sides figure)
NUM_EXAMPLES = 8


class DetectionTask(HandTask):
    """LightningModule for the CenterNet-family hand detectors.

    model: a detector with the :class:`handkit.models.centernet.CenterNet` contract (``stride``,
    ``num_classes``, ``forward`` -> ``center``/``size``/``offset`` [+ ``corners``, ``body``],
    ``decode``). codec: ``radius_rule`` (CenterNet's ``original`` Gaussian radius or the
    ``corrected`` one), ``min_overlap``, ``body_sigma`` (body heatmap Gaussian, heatmap px).
    loss: ``weights`` (:data:`handkit.losses.DETECTION_LOSS_WEIGHTS` keys), ``bio_window``.
    optimizer: see :class:`HandTask`. metric: ``protocol`` (``coco`` | ``oxford``: GT hands <=
    ``small_hand_area`` px² ignored), ``top_k`` detections per image, ``figure_score`` (score
    threshold of the test figure ``detections_test.png`` written into the run folder).
    """

    def __init__(self, **task_config: Any):
        super().__init__(**task_config)
        if self.codec_args["radius_rule"] not in RADIUS_RULES:
            raise ValueError(f"task.codec.radius_rule must be one of {RADIUS_RULES}, got {self.codec_args['radius_rule']!r}")
        check_number("task.codec.min_overlap", self.codec_args["min_overlap"], 0.0, 1.0, lo_open=True)
        check_number("task.codec.body_sigma", self.codec_args["body_sigma"], 0.0, 100.0, lo_open=True)
        self._eval: dict[str, SampleStore] = {}
        self._examples: list[np.ndarray] = []
        self.speed: dict[str, float] = {}  # filled after testing (measure_fps)
        self.assigns_sides = False  # set by decode(): the detector gives each hand a side
        self._input_shape: tuple[int, ...] = (1, 3, 512, 512)

    # ----------------------------------------------------------------- training
    def targets(self, batch: dict[str, torch.Tensor], out_hw: tuple[int, int],
                body_hw: tuple[int, int] | None = None) -> dict[str, torch.Tensor]:
        """Training targets of a batch at the model's output resolution ``out_hw`` (body heatmaps at
        ``body_hw``, default ``out_hw``; :mod:`handkit.codecs`)."""
        labels = batch["labels"]
        # two-class setup: hands of unknown side have label -1 and no class target
        targets = encode_centernet_targets(
            batch["boxes"], labels.clamp(min=0), batch["valid"] & (labels >= 0), self.model.num_classes, out_hw,
            self.model.stride, self.codec_args["radius_rule"], self.codec_args["min_overlap"],
        )
        targets.update(labels=labels.clamp(min=0), sides=batch["sides"])
        targets["body_heatmaps"] = encode_heatmaps(
            batch["body_kp"], batch["body_vis"], body_hw or out_hw, getattr(self.model, "body_stride", self.model.stride),
            self.codec_args["body_sigma"],
        )
        targets["body_visible"] = batch["body_vis"]
        return targets

    def losses(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        out = self.run_model(batch["image"])
        targets = self.targets(batch, tuple(out["center"].shape[-2:]),
                               tuple(out["body"].shape[-2:]) if "body" in out else None)
        body = None
        if "body" in out:  # DuHandLocNet: L_b uses the model's FK ratio, body soft-argmax and body stride
            body = {"fk_ratio": self.model.fk_ratio, "window": self.loss_args["bio_window"],
                    "body_beta": self.model.body_beta, "body_stride": self.model.body_stride}
        terms = detection_total_loss(
            {k: v.float() for k, v in out.items()}, targets, self.loss_args["weights"], self.model.stride, body
        )
        return out, terms

    # ----------------------------------------------------------------- evaluation
    @torch.no_grad()
    def detect(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """Decoded top-k detections of ``images`` in input px (see :meth:`decode`)."""
        return self.decode(self.run_model(images))

    @torch.no_grad()
    def decode(self, out: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Top-k detections of the network outputs ``out``, in input px. ``sides`` (B, K):
        DuHandLocNet's body-assigned side, else the class for a two-class model, else -1."""
        dets = self.model.decode({k: v.float() for k, v in out.items()}, self.metric_args["top_k"])
        self.assigns_sides = "sides" in dets or self.model.num_classes == 2
        if "sides" not in dets:
            dets["sides"] = dets["classes"] if self.model.num_classes == 2 else torch.full_like(dets["classes"], -1)
        return dets

    def evaluation_step(self, stage: str, batch: dict[str, torch.Tensor]) -> None:
        out, terms = self.losses(batch)
        self.log_evaluation_loss(stage, terms["loss"], len(batch["image"]))
        dets = {k: v.cpu().numpy() for k, v in self.decode(out).items()}
        valid, affine = batch["valid"].cpu().numpy(), batch["affine"].double().cpu().numpy()
        gt_boxes, gt_sides = batch["gt_boxes_orig"].cpu().numpy(), batch["sides"].cpu().numpy()
        # detections back to original px (the inverse of the letterbox affine), one entry per image
        boxes = [warp_boxes(cv2.invertAffineTransform(affine[b]), dets["boxes"][b]) for b in range(len(valid))]
        self._eval.setdefault(stage, SampleStore()).add(
            batch["index"], boxes=boxes, scores=list(dets["scores"]), sides=list(dets["sides"]),
            gt_boxes=[gt_boxes[b][valid[b]] for b in range(len(valid))],
            gt_sides=[gt_sides[b][valid[b]] for b in range(len(valid))])
        self._input_shape = tuple(batch["image"].shape)
        if stage == "test" and len(self._examples) < NUM_EXAMPLES:
            n = NUM_EXAMPLES - len(self._examples)
            self._draw_examples(batch["image"][:n], {k: v[:n] for k, v in dets.items()},
                                batch["boxes"][:n].cpu().numpy(), batch["sides"][:n].cpu().numpy(), valid[:n])

    def _draw_examples(self, images: torch.Tensor, dets: dict[str, np.ndarray], gt_boxes: np.ndarray,
                       gt_sides: np.ndarray, gt_valid: np.ndarray) -> None:
        """Detections ``dets`` (numpy, input px) with side labels, and the ground-truth boxes
        ``gt_boxes`` (B, M, 4) input px with sides ``gt_sides`` (B, M) where ``gt_valid`` (B, M),
        drawn on the network's input images with a legend (:func:`handkit.viz.draw_detections`)."""
        rgb = images.permute(0, 2, 3, 1).float().cpu().numpy() * IMAGENET_STD + IMAGENET_MEAN
        rgb = (rgb * 255).clip(0, 255).astype(np.uint8)
        for b in range(len(rgb)):
            hand_points = dets["hand_points"][b] if "hand_points" in dets else None
            self._examples.append(draw_detections(rgb[b], dets["boxes"][b], dets["scores"][b], dets["sides"][b],
                                                  self.metric_args["figure_score"], hand_points,
                                                  gt_boxes[b][gt_valid[b]], gt_sides[b][gt_valid[b]]))

    def finish_evaluation(self, stage: str) -> None:
        store = self._eval.pop(stage, None)
        if store is None:
            return
        acc = store.collect()  # the whole split, once, in dataset order (every rank)
        ev = DetectionEvaluator(self.metric_args["protocol"], self.metric_args["small_hand_area"])
        for b in range(len(acc["index"])):
            ev.update(acc["boxes"][b], acc["scores"][b], acc["sides"][b], acc["gt_boxes"][b], acc["gt_sides"][b])
        m = ev.compute()
        if not self.assigns_sides:  # one class and no body network: no side, so no per-side AP
            m = {k: v for k, v in m.items() if not k.startswith(("left_", "right_"))}
        self.log_evaluation({f"{stage}/{k}": float(v) for k, v in m.items()
                             if isinstance(v, (int, float)) and np.isfinite(v)})

    def on_test_epoch_end(self) -> None:
        super().on_test_epoch_end()
        if self._examples and self.trainer.is_global_zero:
            out = Path(self.trainer.default_root_dir) / "detections_test.png"
            cv2.imwrite(str(out), grid(self._examples, cols=4))
        self._examples = []

    def on_test_end(self) -> None:
        self.speed = self.measure_fps(self._input_shape)

    @torch.no_grad()
    def measure_fps(self, shape: tuple[int, ...], repeats: int = 20) -> dict[str, float]:
        """Eager batch-1 inference frames/s (forward + decoding) on this process's threads; the
        benchmark (benchmarks/bench_detection_speed.py) compares execution paths."""
        was_training = self.model.training
        self.model.eval()
        x = torch.zeros((1, *shape[1:]), device=self.device)
        self.detect(x)  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            self.detect(x)
            times.append(time.perf_counter() - start)
        self.model.train(was_training)
        median = float(np.median(times))
        return {"fps_batch1": 1.0 / median, "ms_batch1": 1000.0 * median, "threads": float(torch.get_num_threads()),
                "input_size": float(shape[-1])}
