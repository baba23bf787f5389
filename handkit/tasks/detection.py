"""Hand detection task: trains CenterNet / HandDetNet / DuHandLocNet and scores COCO AP per side (SPEC §2)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import cv2
import lightning as L
import numpy as np
import torch
from torch import nn

from handkit.checks import check_loss_weights
from handkit.data.codecs import body_heatmap_targets, encode_centernet_targets
from handkit.data.transforms import IMAGENET_MEAN, IMAGENET_STD, warp_boxes
from handkit.losses import detection_total_loss
from handkit.metrics.detection import DetectionEvaluator
from handkit.tasks.optim import adam_multistep, check_optimizer
from handkit.viz import draw_detections, grid

#: test images drawn into ``detections_test.png`` (the detections-with-sides figure)
NUM_EXAMPLES = 8


class DetectionTask(L.LightningModule):
    """LightningModule for the CenterNet-family hand detectors.

    model: a detector with the :class:`handkit.models.centernet.CenterNet` contract (``stride``,
    ``num_classes``, ``forward`` -> ``center``/``size``/``offset`` [+ ``corners``, ``body``],
    ``decode``). loss: ``weights`` (:data:`handkit.losses.DETECTION_LOSS_WEIGHTS` keys),
    ``radius_rule`` (CenterNet's ``original`` Gaussian radius or the ``corrected`` one),
    ``min_overlap``, ``body_sigma`` (body heatmap Gaussian, heatmap px), ``bio_window``.
    optimizer: ``lr``, ``weight_decay``, ``milestones``, ``gamma``, ``interval``.
    metric: ``protocol`` (``coco`` | ``oxford``: GT hands <= ``small_hand_area`` px² ignored),
    ``top_k`` detections per image, ``figure_score`` (score threshold of the test figure
    ``detections_test.png`` written into the run folder).
    """

    def __init__(
        self,
        model: nn.Module,
        loss: dict[str, Any],
        optimizer: dict[str, Any],
        metric: dict[str, Any],
        monitor: str = "val/hand_ap",
    ):
        super().__init__()
        self.save_hyperparameters(ignore=["model"])
        self.model = model
        self.monitor = monitor
        self.loss_args = dict(loss)
        self.optim_args = dict(optimizer)
        check_optimizer(self.optim_args)
        check_loss_weights("task.loss", self.loss_args)
        self.metric_args = dict(metric)
        self._evaluators: dict[str, DetectionEvaluator] = {}
        self._examples: list[np.ndarray] = []
        self.speed: dict[str, float] = {}  # filled after testing (measure_fps)
        self.assigns_sides = False  # set by detect(): the detector gives each hand a side
        self._input_shape: tuple[int, ...] = (1, 3, 512, 512)

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        return self.model(images)

    # ----------------------------------------------------------------- training
    def targets(self, batch: dict[str, torch.Tensor], out_hw: tuple[int, int]) -> dict[str, torch.Tensor]:
        """Training targets of a batch at the model's output resolution."""
        labels = batch["labels"]
        # two-class setup: hands of unknown side have label -1 and no class target
        targets = encode_centernet_targets(
            batch["boxes"], labels.clamp(min=0), batch["valid"] & (labels >= 0), self.model.num_classes, out_hw,
            self.model.stride, self.loss_args.get("radius_rule", "original"), self.loss_args.get("min_overlap", 0.7),
        )
        targets.update(labels=labels.clamp(min=0), sides=batch["sides"])
        targets["body_heatmaps"] = body_heatmap_targets(
            batch["body_kp"], batch["body_vis"], out_hw, self.model.stride, self.loss_args.get("body_sigma", 2.0)
        )
        targets["body_visible"] = batch["body_vis"]
        return targets

    def _loss(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        out = self.model(batch["image"])
        targets = self.targets(batch, tuple(out["center"].shape[-2:]))
        total, terms = detection_total_loss(
            {k: v.float() for k, v in out.items()}, targets, self.loss_args.get("weights"), self.model.stride,
            getattr(self.model, "fk_ratio", 0.3), self.loss_args.get("bio_window", 2),
            getattr(self.model, "body_beta", 100.0),
        )
        return out, {"loss": total, **terms}

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        _, terms = self._loss(batch)
        n = len(batch["image"])
        self.log_dict({f"train/{k}": v for k, v in terms.items() if k != "loss"}, batch_size=n)
        self.log("train/loss", terms["loss"], prog_bar=True, batch_size=n)
        return terms["loss"]

    # ----------------------------------------------------------------- evaluation
    @torch.no_grad()
    def detect(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """Decoded top-k detections of ``images`` in input px (see :meth:`decode`)."""
        return self.decode(self.model(images))

    @torch.no_grad()
    def decode(self, out: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Top-k detections of the network outputs ``out``, in input px. ``sides`` (B, K):
        DuHandLocNet's body-assigned side, else the class for a two-class model, else -1."""
        dets = self.model.decode({k: v.float() for k, v in out.items()}, self.metric_args.get("top_k", 100))
        self.assigns_sides = "sides" in dets or self.model.num_classes == 2
        if "sides" not in dets:
            dets["sides"] = dets["classes"] if self.model.num_classes == 2 else torch.full_like(dets["classes"], -1)
        return dets

    def _evaluator(self, stage: str) -> DetectionEvaluator:
        if stage not in self._evaluators:
            self._evaluators[stage] = DetectionEvaluator(
                self.metric_args.get("protocol", "coco"), self.metric_args.get("small_hand_area", 1500.0)
            )
        return self._evaluators[stage]

    def _eval_step(self, stage: str, batch: dict[str, torch.Tensor]) -> None:
        out, terms = self._loss(batch)
        self.log(f"{stage}/loss", terms["loss"], batch_size=len(batch["image"]), prog_bar=stage == "val")
        dets = {k: v.cpu().numpy() for k, v in self.decode(out).items()}
        valid, affine = batch["valid"].cpu().numpy(), batch["affine"].double().cpu().numpy()
        gt_boxes, gt_sides = batch["gt_boxes_orig"].cpu().numpy(), batch["sides"].cpu().numpy()
        ev = self._evaluator(stage)
        for b in range(len(valid)):  # detections back to original px (the inverse of the letterbox affine)
            boxes = warp_boxes(cv2.invertAffineTransform(affine[b]), dets["boxes"][b])
            ev.update(boxes, dets["scores"][b], dets["sides"][b], gt_boxes[b][valid[b]], gt_sides[b][valid[b]])
        self._input_shape = tuple(batch["image"].shape)
        if stage == "test" and len(self._examples) < NUM_EXAMPLES:
            n = NUM_EXAMPLES - len(self._examples)
            self._draw_examples(batch["image"][:n], {k: v[:n] for k, v in dets.items()})

    def _draw_examples(self, images: torch.Tensor, dets: dict[str, np.ndarray]) -> None:
        """Detections ``dets`` (numpy, input px) with side labels drawn on the network's input images."""
        rgb = images.permute(0, 2, 3, 1).float().cpu().numpy() * IMAGENET_STD + IMAGENET_MEAN
        rgb = (rgb * 255).clip(0, 255).astype(np.uint8)
        for b in range(len(rgb)):
            hand_points = dets["hand_points"][b] if "hand_points" in dets else None
            self._examples.append(draw_detections(rgb[b], dets["boxes"][b], dets["scores"][b], dets["sides"][b],
                                                  self.metric_args.get("figure_score", 0.3), hand_points))

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step("val", batch)

    def test_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._eval_step("test", batch)

    def _finish(self, stage: str) -> None:
        ev = self._evaluators.pop(stage, None)
        if ev is None:
            return
        m = ev.compute()
        if not self.assigns_sides:  # one class and no body network: no side, so no per-side AP
            m = {k: v for k, v in m.items() if not k.startswith(("left_", "right_"))}
        self.log_dict({f"{stage}/{k}": float(v) for k, v in m.items() if isinstance(v, (int, float)) and np.isfinite(v)})

    def on_validation_epoch_end(self) -> None:
        self._finish("val")

    def on_test_epoch_end(self) -> None:
        self._finish("test")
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
    def configure_optimizers(self) -> dict[str, Any]:
        return adam_multistep(self.parameters(), self.optim_args)
