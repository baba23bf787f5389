"""Per-sample evaluation outputs, gathered across data-parallel ranks so that a split is scored once,
whole, whatever the number of processes.

Under DDP, Lightning's ``DistributedSampler`` gives each rank every ``world_size``-th sample of the
split and pads the shards to equal length by repeating samples from the start of the split. A metric
computed per rank would score a shard (and count the repeats); averaging such per-rank metrics is not
the metric of the split (AUC, AP and macro F1 are not means over samples). Each task therefore keeps
its per-sample outputs in a :class:`SampleStore` under the sample's dataset index (``batch["index"]``),
and :meth:`SampleStore.collect` returns, on every rank, each sample of the split exactly once, in
index order: the order one process sees the split in, so the metrics equal a single-process
evaluation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.distributed as dist


def world_size() -> int:
    """Processes in the default process group (1 when none is initialised)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


class SampleStore:
    """Per-sample outputs of one evaluation stage on this rank.

    :meth:`add` takes the batch's dataset indices (B,) and named fields, each holding B samples: a
    numpy array / tensor with B rows (concatenated), or a list of B Python objects (e.g. per-image
    detection arrays of varying length).
    """

    def __init__(self) -> None:
        self._index: list[np.ndarray] = []
        self._fields: dict[str, list[Any]] = {}

    def __len__(self) -> int:
        return int(sum(len(i) for i in self._index))

    def add(self, index: torch.Tensor | np.ndarray | list[int], **fields: Any) -> None:
        idx = np.asarray(index.cpu() if isinstance(index, torch.Tensor) else index, np.int64).reshape(-1)
        values = {name: v.detach().cpu().numpy() if isinstance(v, torch.Tensor) else v for name, v in fields.items()}
        for name, value in values.items():  # check every field before storing any: no half-added batch
            if len(value) != len(idx):
                raise ValueError(f"SampleStore.add: field {name!r} holds {len(value)} samples, the batch {len(idx)}")
        for name, value in values.items():
            self._fields.setdefault(name, []).append(value if isinstance(value, np.ndarray) else list(value))
        self._index.append(idx)

    def _local(self) -> dict[str, Any]:
        out: dict[str, Any] = {"index": np.concatenate(self._index) if self._index else np.zeros(0, np.int64)}
        for name, parts in self._fields.items():
            out[name] = np.concatenate(parts) if isinstance(parts[0], np.ndarray) else [x for p in parts for x in p]
        return out

    def collect(self) -> dict[str, Any]:
        """Every rank's samples (gathered when a process group of more than one rank is running), each
        dataset index once (the first copy; the sampler's padding repeats are dropped), sorted by
        index. Returns ``index`` (N,) and each field: an array with N rows or a list of N objects."""
        parts = [self._local()]
        if world_size() > 1:
            everyone: list[Any] = [None] * world_size()
            dist.all_gather_object(everyone, parts[0])
            parts = [p for p in everyone if len(p["index"])]
        index = np.concatenate([p["index"] for p in parts]) if parts else np.zeros(0, np.int64)
        _, first = np.unique(index, return_index=True)  # sorted indices, position of each one's first copy
        out: dict[str, Any] = {"index": index[first]}
        names = {name for p in parts for name in p if name != "index"}
        for name in sorted(names):
            if isinstance(parts[0][name], np.ndarray):
                out[name] = np.concatenate([p[name] for p in parts])[first]
            else:
                flat = [x for p in parts for x in p[name]]
                out[name] = [flat[i] for i in first]
        return out
