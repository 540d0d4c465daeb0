"""Hand model cost inside the tracker's inner loop, on the current JAX backend (CPU by default).

One 8-frame window: forward kinematics (vertices + 21 joints), per-bone capsules and the hand
SDF at 2000 points per frame; also its gradient with respect to the hand parameters (what each
optimisation step pays). Prints JSON: compile time (first call) and steady-state time (minimum
over repeats, ``block_until_ready``), in milliseconds.
"""

from __future__ import annotations

import argparse
import json
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from grag_jax.hand import default_hand, hand_capsules, hand_forward, hand_sdf


def _time(fn, args, repeats: int) -> tuple[float, float]:
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return compile_s, best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--points", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    hand = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), default_hand())
    rng = np.random.default_rng(0)
    t, n = args.frames, args.points
    betas = jnp.asarray(rng.normal(size=10), dtype=jnp.float32)
    pose = jnp.asarray(rng.normal(scale=0.3, size=(t, 45)), dtype=jnp.float32)
    orient = jnp.asarray(rng.normal(size=(t, 3)), dtype=jnp.float32)
    transl = jnp.asarray(rng.normal(scale=0.05, size=(t, 3)), dtype=jnp.float32)
    points = jnp.asarray(rng.normal(scale=0.08, size=(t, n, 3)), dtype=jnp.float32)

    # The model is an argument, not a closure: closed-over arrays become XLA constants that
    # the compiler folds (much slower compiles for no run-time gain).
    def forward_and_sdf(hand, pose, orient, transl, points):
        out = hand_forward(hand, betas, pose, orient, transl, 1.0)
        sdf = hand_sdf(hand_capsules(hand, out), points)
        return out.vertices, out.joints, sdf

    def loss(pose, orient, transl, hand, points):
        vertices, joints, sdf = forward_and_sdf(hand, pose, orient, transl, points)
        return jnp.sum(jnp.maximum(-sdf, 0.0) ** 2) + jnp.sum(joints**2) + jnp.sum(vertices)

    fwd = eqx.filter_jit(forward_and_sdf)
    grad = eqx.filter_jit(jax.value_and_grad(loss, argnums=(0, 1, 2)))
    fk_only = eqx.filter_jit(lambda h, p, o, tr: hand_forward(h, betas, p, o, tr))
    results = {}
    for name, fn, fargs in (
        ("forward_kinematics", fk_only, (hand, pose, orient, transl)),
        ("forward_kinematics_and_sdf", fwd, (hand, pose, orient, transl, points)),
        ("value_and_grad", grad, (pose, orient, transl, hand, points)),
    ):
        compile_s, steady_s = _time(fn, fargs, args.repeats)
        results[name] = {"compile_ms": round(1e3 * compile_s, 2),
                         "steady_ms": round(1e3 * steady_s, 3)}  # fmt: skip
    print(
        json.dumps(
            {
                "benchmark": "hand",
                "backend": jax.default_backend(),
                "device": str(jax.devices()[0]),
                "dtype": "float32",
                "frames": t,
                "sdf_points_per_frame": n,
                "vertices": hand.num_vertices,
                "capsules": int(
                    hand_capsules(hand, fk_only(hand, pose, orient, transl)).radius.shape[-1]
                ),
                "repeats": args.repeats,
                "units": "ms",
                "results": results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
