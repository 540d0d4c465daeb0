"""How far one objective step is from this machine's limit: the work of a step against its peak.

Counts the work of one value-and-gradient of an 8-frame window at the paper's sizes (2000
object Gaussians, 64 neighbours, the full hand, 480 x 640) from its shapes: the SoG pair
energies (floating-point operations, exponentials, gathers and scatter-adds per pair), the
image lookups (bilinear: 4 gathers per point and map), the SDF grid lookups (trilinear: 8),
the hand capsule distances and the hand's skinning. Measures this machine's rates for each
kind of work with jitted kernels large enough to reach steady state (one device: one core's
worth of the work, as the window solve runs), and prints the lower bound per kind, its sum,
and, with ``--measure``, the objective's measured step (`bench_objective.py`'s window).

    python benchmarks/bench_bound.py [--measure] [--repeats 20]

A bound, not a prediction: it assumes every gather hits the cache (the tables of one frame
fit in L2) and that arithmetic overlaps nothing; the gap to the measured step is the cost of
everything the count leaves out (control flow of the per-frame loop, selections, small
operations and their dispatch).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def _best_seconds(fn, *args, repeats: int) -> float:
    import jax

    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def machine_rates(repeats: int) -> dict[str, float]:
    """Operations per second of this machine for each kind of work (float32, one device)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    rng = np.random.default_rng(0)
    n = 1 << 22
    a = jnp.asarray(rng.normal(size=(1024, 1024)), jnp.float32)
    x = jnp.asarray(rng.uniform(-4, 0, size=n), jnp.float32)
    table = jnp.asarray(rng.normal(size=1024), jnp.float32)
    idx = jnp.asarray(rng.integers(0, 1024, size=n), jnp.int32)
    matmul = jax.jit(lambda m: m @ m)
    exp = jax.jit(jnp.exp)
    gather = jax.jit(lambda t, i: t[i])
    scatter = jax.jit(lambda i, v: jnp.zeros(1024, v.dtype).at[i].add(v))
    # A fused multiply-add chain per element: the rate of dependent elementwise arithmetic.
    fma = jax.jit(lambda v: (((v * 1.1 + 0.3) * 0.9 + 0.1) * 1.05 + 0.2) * 0.95 + 0.4)
    return {
        "matmul_flops_per_s": 2 * 1024**3 / _best_seconds(matmul, a, repeats=repeats),
        "elementwise_flops_per_s": 8 * n / _best_seconds(fma, x, repeats=repeats),
        "exp_per_s": n / _best_seconds(exp, x, repeats=repeats),
        "gather_per_s": n / _best_seconds(gather, table, idx, repeats=repeats),
        "scatter_add_per_s": n / _best_seconds(scatter, idx, x, repeats=repeats),
    }


def step_work(
    frames: int = 8,
    object_gaussians: int = 2000,
    neighbours: int = 64,
    hand_vertices: int = 778,
    capsules: int = 20,
    contact_zone: int = 100,
) -> dict[str, dict[str, float]]:
    """Work of one value and gradient of the window objective, per kind, from its shapes.

    Per SoG pair (isotropic, with the closed-form derivative): 4 gathers (three image planes
    and the active flag), 1 scatter-add, 1 exponential and about 30 elementwise operations
    (15 in the value, 15 in the derivative sums). Image lookups: the object points are read
    in the hand mask (gate), the object mask (depth, silhouette) and the depth map, the hand
    vertices in both masks and the depth map: 7 bilinear lookups of 4 gathers, doubled for
    the gradient. SDF grid: the hand vertices and the contact zone (8 gathers, doubled).
    Capsules: every object point against every capsule (about 25 operations, doubled).
    Skinning: 16 joint transforms per vertex and the pose blend shapes (135 x 3 per vertex),
    a multiply-add each, tripled for the gradient.
    """
    pairs = frames * object_gaussians * neighbours
    lookups = frames * (4 * object_gaussians + 3 * hand_vertices)
    return {
        "sog_pairs": {
            "gather": 4 * pairs,
            "scatter_add": pairs,
            "exp": pairs,
            "elementwise_flops": 30 * pairs,
        },
        "image_lookups": {"gather": 2 * 4 * lookups, "elementwise_flops": 2 * 8 * lookups},
        "sdf_grid": {
            "gather": 2 * 8 * frames * (hand_vertices + contact_zone),
            "elementwise_flops": 2 * 24 * frames * (hand_vertices + contact_zone),
        },
        "hand_capsules": {"elementwise_flops": 2 * 25 * frames * object_gaussians * capsules},
        "skinning": {"matmul_flops": 3 * 2 * frames * hand_vertices * (16 * 12 + 135 * 3)},
    }


_RATE_OF = {
    "gather": "gather_per_s",
    "scatter_add": "scatter_add_per_s",
    "exp": "exp_per_s",
    "elementwise_flops": "elementwise_flops_per_s",
    "matmul_flops": "matmul_flops_per_s",
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--measure", action="store_true", help="also time the objective step")
    ns = parser.parse_args(argv)
    import jax

    rates = machine_rates(ns.repeats)
    work = step_work()
    bound_ms = {
        part: 1e3 * sum(count / rates[_RATE_OF[kind]] for kind, count in kinds.items())
        for part, kinds in work.items()
    }
    result = {
        "benchmark": "objective step lower bound",
        "units": {
            "rates": "operations per second",
            "work": "operations per step",
            "bound_ms": "ms",
            "measured_step_min_ms": "ms",
        },
        "backend": jax.default_backend(),
        "cpu_count": os.cpu_count(),
        "machine": platform.machine(),
        "rates": {k: float(f"{v:.4g}") for k, v in rates.items()},
        "work": work,
        "bound_ms": {k: round(v, 3) for k, v in bound_ms.items()},
        "bound_total_ms": round(sum(bound_ms.values()), 3),
    }
    if ns.measure:
        from bench_objective import build_window, time_value_and_grad

        y, args = build_window()
        timing = time_value_and_grad(y, args, ns.repeats)
        result["measured_step_min_ms"] = timing["step_min_ms"]
        result["measured_over_bound"] = round(timing["step_min_ms"] / sum(bound_ms.values()), 1)
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
