"""The two float32 GEMM backends of a CPU torch build side by side, at the networks' layer shapes: MKL (``torch.mm``,
``F.linear``, what SB3's SAC runs) and oneDNN (sb3_vib/linear.py's path). The measurement behind ``USE_ONEDNN``'s
default and ``ONEDNN_MIN_MACS``; benchmarks/throughput.py writes its table."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import torch as th

import sb3_vib.linear as linear_layers

SHAPES = (
    (4096, 300, 300),  # a Table 2 hidden layer at 16 x 256 rows
    (4096, 256, 256),
    (4096, 128, 128),  # benchmarks/meta_configs.py's CPU-scaled nets
    (4096, 31, 300),  # a first layer: (s, z, a) in
    (1600, 200, 200),  # the encoder's hidden layers (16 x 100 context rows)
    (1024, 300, 300),
    (256, 300, 300),
)


@contextmanager
def mkl_gemms() -> Iterator[None]:
    """Every product on MKL, as ``SB3_VIB_ONEDNN=0`` sets it: the same step, the other backend."""
    saved, linear_layers.USE_ONEDNN = linear_layers.USE_ONEDNN, False
    try:
        yield
    finally:
        linear_layers.USE_ONEDNN = saved


def _best_cpu_seconds(fns: dict[str, Callable[[], object]], repeats: int, n_rounds: int) -> dict[str, float]:
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(n_rounds):
        for name, fn in fns.items():
            fn()
            start = time.process_time()
            for _ in range(repeats):
                fn()
            best[name] = min(best[name], (time.process_time() - start) / repeats)
    return best


def _layer_products(x: th.Tensor, weight: th.Tensor, grad: th.Tensor) -> dict[str, Callable[[], object]]:
    return {
        "mkl_fwd": lambda: th.mm(x, weight.t()),
        "onednn_fwd": lambda: linear_layers._onednn(x, weight, None),
        "mkl_dx": lambda: th.mm(grad, weight),
        "onednn_dx": lambda: linear_layers._onednn(grad, weight.t(), None),
    }


def backend_rows(n_rounds: int = 5) -> list[str]:
    """Per shape (rows x in -> out): GFLOP/s (CPU time, best of ``n_rounds`` interleaved rounds) of the forward
    product x W^T and of the input gradient dY W on each backend, and which one sb3_vib/linear.py takes there."""
    if not linear_layers.USE_ONEDNN:
        return ["| (oneDNN path off: no usable op in this torch build, or SB3_VIB_ONEDNN=0) | | | | | | |"]
    rows_out = []
    for rows, fan_in, fan_out in SHAPES:
        fns = _layer_products(th.randn(rows, fan_in), th.randn(fan_out, fan_in), th.randn(rows, fan_out))
        macs = rows * fan_in * fan_out
        t = _best_cpu_seconds(fns, repeats=max(3, int(2e8 / macs)), n_rounds=n_rounds)
        gflops = {k: 2 * macs / v / 1e9 for k, v in t.items()}
        speedup = (t["mkl_fwd"] + t["mkl_dx"]) / (t["onednn_fwd"] + t["onednn_dx"])
        taken = "oneDNN" if macs >= linear_layers.ONEDNN_MIN_MACS else "MKL"
        rows_out.append(
            f"| {rows:,} x {fan_in} -> {fan_out} | {gflops['mkl_fwd']:.0f} | {gflops['onednn_fwd']:.0f} | "
            f"{gflops['mkl_dx']:.0f} | {gflops['onednn_dx']:.0f} | {speedup:.2f}x | {taken} |"
        )
    return rows_out


BACKEND_HEADER = (
    "| layer (rows x in -> out) | MKL forward GFLOP/s | oneDNN forward | MKL dX | oneDNN dX | "
    "oneDNN speed-up (forward + dX) | sb3_vib takes |\n|---|---|---|---|---|---|---|"
)
