"""count_traces: one trace per new program, none when only values change."""

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest

from grag_jax.runtime import count_traces


def test_counts_traces_per_function_and_only_inside_the_block():
    @jax.jit
    def scaled(x):
        return 2.0 * x

    @eqx.filter_jit
    def shifted(x, offset: int):
        return x + offset

    with count_traces() as traces:
        scaled(jnp.ones(3))
        scaled(jnp.zeros(3))  # new values: same program
        scaled(jnp.ones(4))  # new shape: a new trace
        shifted(jnp.ones(3), 1)
        shifted(jnp.ones(3), 2)  # a new static argument: a new trace
    assert traces["scaled"] == 2 and traces["shifted"] == 2
    scaled(jnp.ones(5))  # outside the block: not counted
    assert traces["scaled"] == 2
    with count_traces() as again:
        scaled(jnp.ones(3))
        shifted(jnp.zeros(3), 1)
    assert not again


def test_the_listener_is_removed_when_the_block_raises():
    @jax.jit
    def negated(x):
        return -x

    with pytest.raises(RuntimeError), count_traces() as traces:
        raise RuntimeError("stop")
    negated(jnp.ones(2))
    assert not traces
