"""Per-frame evaluation with the gradient in the primal pass (``map_frames``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from grag_jax.objective._frames import map_frames


def _loss(variables, frame_data, shared):
    x, s = variables
    target, weight = frame_data
    value = weight * jnp.sum(jnp.sin(x * s) - target) ** 2 + shared * s**3
    return value, {"value": value, "norm": jnp.sum(x * x)}


def _problem():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(5, 7)))
    s = jnp.asarray(rng.uniform(0.5, 1.5, size=5))
    frame_data = (jnp.asarray(rng.normal(size=(5, 7))), jnp.asarray(rng.uniform(size=5)))
    return (x, s), frame_data, jnp.asarray(0.3)


def _plain(variables, frame_data, shared):
    return jnp.sum(jax.vmap(_loss, in_axes=(0, 0, None))(variables, frame_data, shared)[0])


@pytest.mark.parametrize("loop", ["map", "vmap"])
def test_values_and_derivatives_equal_plain_autodiff(loop):
    variables, frame_data, shared = _problem()

    def fused(v):
        return jnp.sum(map_frames(_loss, v, frame_data, shared, loop=loop)[0])

    np.testing.assert_allclose(fused(variables), _plain(variables, frame_data, shared))
    g_fused = jax.grad(fused)(variables)
    g_plain = jax.grad(lambda v: _plain(v, frame_data, shared))(variables)
    for a, b in zip(jax.tree.leaves(g_fused), jax.tree.leaves(g_plain), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12)
    # forward and reverse mode, first and second order, against finite differences
    check_grads(jax.jit(fused), (variables,), order=2, modes=("fwd", "rev"))
    values, aux = jax.jit(lambda v: map_frames(_loss, v, frame_data, shared, loop=loop))(variables)
    np.testing.assert_allclose(aux["value"], values)


def test_data_and_shared_are_constants_and_aux_has_no_tangent():
    variables, frame_data, shared = _problem()

    def of_data(target):
        return jnp.sum(map_frames(_loss, variables, (target, frame_data[1]), shared)[0])

    assert np.all(np.asarray(jax.grad(of_data)(frame_data[0])) == 0.0)
    aux_tangent = jax.jvp(
        lambda v: map_frames(_loss, v, frame_data, shared)[1]["norm"],
        (variables,),
        (jax.tree.map(jnp.ones_like, variables),),
    )[1]
    assert np.all(np.asarray(aux_tangent) == 0.0)


def test_unknown_loop_is_rejected():
    variables, frame_data, shared = _problem()
    with pytest.raises(ValueError, match="frame loop"):
        map_frames(_loss, variables, frame_data, shared, loop="scan")


_SPLIT = r"""
import json, sys
from grag_jax.runtime import use_cpu_devices
use_cpu_devices(2)
import jax, jax.numpy as jnp, numpy as np
from jax.test_util import check_grads
jax.config.update("jax_enable_x64", True)
sys.path.insert(0, sys.argv[1])
from test_frames import _loss, _plain
from grag_jax.objective._frames import map_frames, split_frames
rng = np.random.default_rng(0)
variables = (jnp.asarray(rng.normal(size=(6, 7))), jnp.asarray(rng.uniform(0.5, 1.5, size=6)))
frame_data = (jnp.asarray(rng.normal(size=(6, 7))), jnp.asarray(rng.uniform(size=6)))
shared = jnp.asarray(0.3)
block = lambda v, d, s: map_frames(_loss, v, d, s)

def split(v):
    values, aux = split_frames(block, (v, frame_data), shared, devices=2)
    return jnp.sum(values), aux

value, aux = jax.jit(split)(variables)
grad = jax.jit(jax.grad(lambda v: split(v)[0]))(variables)
grad_plain = jax.grad(lambda v: _plain(v, frame_data, shared))(variables)
check_grads(jax.jit(lambda v: split(v)[0]), (variables,), order=1, modes=("fwd", "rev"))
try:
    split_frames(block, ((variables[0][:5], variables[1][:5]),
                         (frame_data[0][:5], frame_data[1][:5])), shared, devices=2)
    refused = ""
except ValueError as err:
    refused = str(err)
print(json.dumps({
    "value": [float(value), float(_plain(variables, frame_data, shared))],
    "aux_shape": list(aux["value"].shape),
    "grad_error": max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(grad, grad_plain)),
    "refused": refused,
}))
"""


def test_frames_split_over_two_devices_give_the_same_values_and_derivatives():
    """``split_frames`` over two host devices (a subprocess: the device count is fixed when
    JAX starts): the same values, gradients (forward and reverse against finite
    differences) and per-frame outputs as one device; a frame count that does not divide is
    refused in one line."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    proc = subprocess.run(
        [sys.executable, "-c", _SPLIT, str(Path(__file__).parent)],
        capture_output=True,
        text=True,
        check=True,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    np.testing.assert_allclose(*out["value"], rtol=1e-12)
    assert out["aux_shape"] == [6]
    assert out["grad_error"] < 1e-12
    assert "5 frames do not split into 2 devices" in out["refused"]


def test_split_over_more_devices_than_present_is_refused():
    from grag_jax.objective._frames import split_frames

    variables, frame_data, shared = _problem()
    block = lambda v, d, s: map_frames(_loss, v, d, s)
    with pytest.raises(ValueError, match="2 devices asked for, 1 present"):
        split_frames(block, (variables, frame_data), shared, devices=2)
