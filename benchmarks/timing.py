"""The measuring parts the speed benchmarks share: interleaved timing rounds, FLOP counts, the
matmul practical peak and ONNX Runtime session options."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable

import numpy as np
import onnxruntime as ort
import torch
from torch.utils.flop_counter import FlopCounterMode

from handkit.config import cpu_has_native_bf16


def time_interleaved(calls: list[Callable[[], object]], warmup: int, repeats: int,
                     inference: bool = True) -> list[np.ndarray]:
    """Seconds per call of each callable: ``warmup`` untimed calls each, then ``repeats`` rounds
    calling each once, so that all share the background load (under ``inference_mode`` unless
    ``inference`` is False, e.g. for training steps)."""
    times: list[list[float]] = [[] for _ in calls]
    with torch.inference_mode() if inference else contextlib.nullcontext():
        for fn in calls:
            for _ in range(warmup):
                fn()
        for _ in range(repeats):
            for fn, out in zip(calls, times):
                start = time.perf_counter()
                fn()
                out.append(time.perf_counter() - start)
    return [np.array(t) for t in times]


def count_flops(net: torch.nn.Module, x) -> int:
    """FLOPs (2 per multiply-add, ``FlopCounterMode``'s counted ops) of one forward of ``net`` on ``x``."""
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        net(x)
    return counter.get_total_flops()


def matmul_runners(n: int) -> list[tuple[str, Callable[[], object], int]]:
    """(dtype ``fp32`` / ``bf16``, call, FLOPs) of an (n x n) @ (n x n) matmul (2 n^3 FLOPs) in fp32
    and, where the CPU has native bf16, in bf16: the practical peak a network's path is compared with."""
    dtypes = {"fp32": torch.float32, **({"bf16": torch.bfloat16} if cpu_has_native_bf16() else {})}
    runners = []
    for key, dtype in dtypes.items():
        a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
        runners.append((key, lambda a=a, b=b: torch.mm(a, b), 2 * n**3))
    return runners


def ort_session_options(threads: int) -> ort.SessionOptions:
    """All graph optimisations, ``threads`` intra-op threads, one inter-op thread; intra-op threads
    spin only under ``OMP_WAIT_POLICY=ACTIVE`` (as torch's OpenMP threads then do)."""
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    spinning = os.environ.get("OMP_WAIT_POLICY", "").upper() == "ACTIVE"
    options.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
    return options
