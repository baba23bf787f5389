"""Gesture classification task: trains HandClasNet or one of its single streams (paper B, SPEC §5)
and scores top-1 accuracy, per-class accuracy, macro F1 and the confusion matrix (torchmetrics)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchmetrics.functional.classification import (
    multiclass_accuracy,
    multiclass_confusion_matrix,
    multiclass_f1_score,
)

from handkit.hand.gestures import class_set
from handkit.losses import gesture_classification_loss
from handkit.tasks.base import HandTask
from handkit.tasks.gather import SampleStore


def score_gestures(log_prob: torch.Tensor, labels: torch.Tensor, num_classes: int) -> dict[str, Any]:
    """(N, C) scores and (N,) labels -> ``accuracy`` (top-1, over samples), ``macro_f1``,
    ``per_class_accuracy`` (C,) (recall of each class; NaN where the class has no sample) and
    ``confusion`` (C, C) counts, rows = true class, columns = predicted."""
    acc = multiclass_accuracy(log_prob, labels, num_classes, average="micro")
    f1 = multiclass_f1_score(log_prob, labels, num_classes, average="macro")
    confusion = multiclass_confusion_matrix(log_prob, labels, num_classes)
    support = confusion.sum(1)
    per_class = torch.where(support > 0, confusion.diagonal() / support.clamp(min=1), torch.nan)
    return {"accuracy": float(acc), "macro_f1": float(f1), "per_class_accuracy": per_class.tolist(),
            "confusion": confusion.tolist(), "support": support.tolist()}


class GestureTask(HandTask):
    """LightningModule for static gesture classification.

    model: :class:`handkit.models.handclasnet.HandClasNet` (one or two streams). codec: unused
    (the crop is the data step). loss: ``joint`` (False: cross-entropy per stream, as paper B
    trains its streams; True: NLL of the fused output), see
    :func:`handkit.losses.gesture_classification_loss`. metric: ``classes`` (the class-set name,
    for the labels of the per-class figures). Logged per stage: ``accuracy`` and ``macro_f1`` of
    the fused output and ``accuracy_<stream>`` of each stream of a two-stream model;
    ``curves[stage]`` holds the class labels, per-class accuracy, support and confusion matrix;
    after testing, ``speed`` holds eager batch-1 frames/s and ``confusion_test.png`` is written
    into the run folder.
    """

    def __init__(self, **task_config: Any):
        super().__init__(**task_config)
        self.class_labels = class_set(self.metric_args["classes"]).labels
        if len(self.class_labels) != self.model.num_classes:
            raise ValueError(f"task.metric.classes {self.metric_args['classes']!r} has {len(self.class_labels)} "
                             f"classes but the model has {self.model.num_classes}")
        self.curves: dict[str, dict[str, Any]] = {}
        self.speed: dict[str, float] = {}
        self._eval: dict[str, SampleStore] = {}

    def batch_size(self, batch: dict[str, Any]) -> int:
        return len(batch["label"])

    def forward(self, inputs: dict[str, torch.Tensor]) -> dict[str, Any]:
        return self.run_model(inputs)

    def losses(self, batch: dict[str, Any]) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
        if "depth" in self.model.streams and not bool(batch["has_depth"].all()):
            raise ValueError("the model has a depth stream but the batch holds samples without depth "
                             "(samples.depth_path is null); train an RGB-only model (experiment=cls_rgb)")
        out = self.run_model({s: batch[s] for s in self.model.streams})
        return out, gesture_classification_loss(out, batch["label"], joint=bool(self.loss_args.get("joint", False)))

    def evaluation_step(self, stage: str, batch: dict[str, Any]) -> None:
        out, terms = self.losses(batch)
        self.log_evaluation_loss(stage, terms["loss"], self.batch_size(batch))
        self._eval.setdefault(stage, SampleStore()).add(
            batch["index"], label=batch["label"], fused=out["log_prob"].float(),
            **{s: z.float() for s, z in out["logits"].items()})

    def finish_evaluation(self, stage: str) -> None:
        store = self._eval.pop(stage, None)
        if store is None or not len(store):
            return
        acc = store.collect()  # the whole split, once, in dataset order (every rank)
        labels = torch.from_numpy(acc["label"])
        c = self.model.num_classes
        m = score_gestures(torch.from_numpy(acc["fused"]), labels, c)
        logged = {f"{stage}/accuracy": m["accuracy"], f"{stage}/macro_f1": m["macro_f1"]}
        if len(self.model.streams) > 1:
            for s in self.model.streams:
                logged[f"{stage}/accuracy_{s}"] = score_gestures(torch.from_numpy(acc[s]), labels, c)["accuracy"]
        self.log_evaluation(logged)
        self.curves[stage] = {"classes": list(self.class_labels), "per_class_accuracy": m["per_class_accuracy"],
                              "support": m["support"], "confusion": m["confusion"]}

    def on_test_epoch_end(self) -> None:
        super().on_test_epoch_end()
        if "test" in self.curves and self.trainer.is_global_zero:
            from handkit.plots import plot_confusion

            plot_confusion(np.array(self.curves["test"]["confusion"]), self.class_labels,
                           Path(self.trainer.default_root_dir) / "confusion_test.png",
                           title=f"test, {type(self.model).__name__} {'+'.join(self.model.streams)}")

    def on_test_end(self) -> None:
        self.speed = self.measure_fps()

    @torch.no_grad()
    def measure_fps(self, repeats: int = 20) -> dict[str, float]:
        """Batch-1 frames/s of the classifier (every stream and the fusion) on this process's
        threads and the task's :attr:`inference` path (eager as built when None), median of
        ``repeats`` after a warm-up; the crop step is not included."""
        was_training = self.model.training
        self.model.eval()
        size = self.model.input_size
        x = {"rgb": torch.zeros(1, 3, size, size, device=self.device),
             "depth": torch.zeros(1, 1, size, size, device=self.device)}
        self.run_model(x)
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            self.run_model(x)
            times.append(time.perf_counter() - start)
        self.model.train(was_training)
        median = float(np.median(times))
        return {"fps_batch1": 1.0 / median, "ms_batch1": 1000.0 * median, "threads": float(torch.get_num_threads()),
                "input_size": float(size)}
