"""Batched window solves: one compiled program for every window of every sequence.

A *task* is one window of one sequence: its initial variables, preprocessed data, the
sequence's object SoG and shape, the hand betas and the scale clamp bounds. Tasks are stacked
along a leading axis (the windows of a sequence in parallel mode, the sequences of a batch,
or both) and the batch size is kept constant (padded), so the program compiles once. On
accelerators the batch is solved with ``vmap`` and sharded over ``jax.devices()`` when there
are several, so a dataset spreads over all GPUs of a machine (or all hosts under
``jax.distributed``). On the CPU a host loop solves the real tasks one per host device per
call (see :func:`solve_layout`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..config import ConfigError, GragConfig
from ..hand import HandModel
from ..objective import (
    LossWeights,
    ObjectiveArgs,
    ObjectiveConfig,
    ObjectShape,
    WindowData,
    WindowVariables,
)
from ..runtime import stored_program_call
from ..sog import ObjectSoG
from ._candidates import choose_pose_candidates
from ._models import pad_object_shape
from ._optimise import ScaleBounds, learning_rates, optimise_window, optimise_window_optimistix
from ._unseen import hold_unseen_hands

__all__ = [
    "WindowTask",
    "frame_split",
    "solve_layout",
    "solve_tasks",
    "stack_tasks",
    "take_rows",
]


@eqx.filter_jit
def take_rows(tree, index):
    """Rows ``index`` of every array leaf of ``tree``, as one small program.

    Host code that indexes a stacked batch leaf by leaf dispatches one operation per leaf,
    and compiles one per leaf shape the first time: on two cores those compiles added up to
    seconds per run. ``index`` must be an array (a Python int would be a static argument: one
    program per value).
    """
    return jax.tree.map(lambda a: a[index] if eqx.is_array(a) else a, tree)


@eqx.filter_jit
def _stack(trees):
    """Stack a list of trees along a new leading axis (one program per list length)."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *trees)


@eqx.filter_jit
def _gather_calls(outputs, rows, batched: bool):
    """The per-call outputs of the CPU loop as one batch, its rows picked by ``rows``."""
    join = jnp.concatenate if batched else jnp.stack
    return jax.tree.map(lambda *leaves: join(leaves)[rows], *outputs)


class WindowTask(eqx.Module):
    """One window's inputs (everything that differs between windows and sequences)."""

    y0: WindowVariables
    data: WindowData
    object_sog: ObjectSoG
    object_shape: ObjectShape
    hand_betas: jax.Array
    bounds: ScaleBounds
    # A two-hand window's second hand's betas (its model is `solve_tasks`' ``other_hand``);
    # None in a single-hand window, whose program is then the one before two hands existed.
    other_hand_betas: jax.Array | None = None


def stack_tasks(tasks: Sequence[WindowTask], size: int | None = None) -> WindowTask:
    """Stack tasks along a new leading axis, padded to ``size`` by repeating the last one."""
    tasks = list(tasks)
    size = len(tasks) if size is None else size
    if not 0 < len(tasks) <= size:
        raise ValueError(f"stack_tasks: {len(tasks)} tasks for a batch of {size}")
    n_gauss = {int(t.object_sog.means.shape[0]) for t in tasks}
    if len(n_gauss) > 1:
        raise ValueError(
            f"sequences in one batch must have the same number of object Gaussians; got "
            f"{sorted(n_gauss)} (set sog.num_object_gaussians no larger than the smallest asset)"
        )
    dims = tuple(int(max(t.object_shape.sdf.shape[a] for t in tasks)) for a in range(3))
    tasks = [
        eqx.tree_at(lambda t: t.object_shape, t, pad_object_shape(t.object_shape, dims))
        for t in tasks
    ]
    tasks = tasks + [tasks[-1]] * (size - len(tasks))
    return _stack(tasks)


def _solve_one(task: WindowTask, hands, weights, rates, objective_config, opt):
    hand, other_hand = hands
    args = ObjectiveArgs(
        data=task.data,
        object_sog=task.object_sog,
        object_shape=task.object_shape,
        hand=hand,
        hand_betas=task.hand_betas,
        weights=weights,
        config=objective_config,
        other_hand_model=other_hand,
        other_hand_betas=task.other_hand_betas,
    )
    y0 = task.y0
    if opt["pose_candidates"]:
        y0 = choose_pose_candidates(
            y0, args, opt["candidate_margin"], np.radians(opt["jump_threshold_deg"])
        )[0]
    if opt["solver"] == "adamw":
        y, history = optimise_window(
            y0,
            args,
            rates,
            task.bounds,
            steps=opt["steps"],
            beta1=opt["beta1"],
            beta2=opt["beta2"],
            weight_decay=opt["weight_decay"],
            lr_schedule=opt["lr_schedule"],
        )
    else:
        y, history = optimise_window_optimistix(
            y0, args, rates, task.bounds, solver=opt["solver"], max_steps=opt["max_steps"]
        )
    if opt["hold_unseen_hand"]:
        y = hold_unseen_hands(y, y0, task.data)
    return y, history


@functools.partial(eqx.filter_jit, donate="none")
def _solve_batch(tasks, hands, weights, rates, objective_config, opt_items):
    """Every task of the batch side by side (``vmap``): accelerators."""
    opt = dict(opt_items)
    solve = lambda t: _solve_one(t, hands, weights, rates, objective_config, opt)
    return jax.vmap(solve)(tasks)


def _solve_single_traced(task, hands, weights, rates, objective_config, opt_items):
    return _solve_one(task, hands, weights, rates, objective_config, dict(opt_items))


def _solve_single(task, hands, weights, rates, objective_config, opt_items):
    """One task (no batch axis): the CPU program, called once per window.

    Kept as a stored program (`grag_jax.runtime.stored_program_call`): a rerun of the same
    shapes and settings loads it instead of tracing the objective again.
    """
    args = (task, hands, weights, rates, objective_config, opt_items)
    out_tree = jax.tree.structure((task.y0, 0))  # (variables, loss history)
    return stored_program_call("window_solve", _solve_single_traced, args, out_tree)


def _solve_per_device(tasks, hands, weights, rates, objective_config, opt_items, devices):
    """One task per host device (a batch of ``devices`` tasks), side by side (``shard_map``).

    A stored program, as `_solve_single`.
    """
    args = (tasks, hands, weights, rates, objective_config, opt_items, devices)
    out_tree = jax.tree.structure((tasks.y0, 0))
    return stored_program_call("window_solve_devices", _solve_per_device_traced, args, out_tree)


def _solve_per_device_traced(tasks, hands, weights, rates, objective_config, opt_items, devices):
    opt = dict(opt_items)
    mesh = Mesh(np.asarray(jax.devices()[:devices]), ("batch",))
    arrays, static = eqx.partition((tasks, hands, weights, rates), eqx.is_array)
    batch_spec = jax.tree.map(lambda _: PartitionSpec("batch"), arrays[0])
    rest_spec = jax.tree.map(lambda _: PartitionSpec(), arrays[1:])

    def local(arrs):
        t, h, w, r = eqx.combine(arrs, static)
        one = jax.tree.map(lambda a: a[0], t)
        out = _solve_one(one, h, w, r, objective_config, opt)
        return jax.tree.map(lambda a: a[None], out)

    return jax.shard_map(
        local, mesh=mesh, in_specs=((batch_spec, *rest_spec),), out_specs=PartitionSpec("batch")
    )(arrays)


def solve_layout(batch: int) -> tuple[str, int]:
    """How a batch of ``batch`` windows is laid out: (strategy, devices per program call).

    On accelerators ``vmap`` runs the windows side by side (padding included: one static
    shape), sharded over every device when the batch divides evenly. On the CPU the windows
    are solved in a host loop (``loop``), one window per host device per call (``shard_map``
    over the devices when there are several): the padding that keeps a batched program's
    shape static is then never solved (a parallel-mode chunk of 8 windows for a 9-frame clip
    holds 2 real ones), and one window's working set stays in cache (on a single CPU device
    the batched gathers and scatters of the SoG term were measured 3x slower than the
    unbatched ones).
    """
    num_devices = len(jax.devices())
    if jax.default_backend() != "cpu":
        sharded = num_devices > 1 and batch % num_devices == 0
        return "vmap", num_devices if sharded else 1
    return "loop", min(num_devices, batch)


def frame_split(objective_config: ObjectiveConfig, frames: int, batch: int) -> ObjectiveConfig:
    """``objective_config`` with ``frame_devices`` resolved for a batch of ``batch`` windows
    of ``frames`` frames each.

    A window's frames are spread over the host devices only where the CPU layout solves one
    window per call (`solve_layout`: a batch of one, as in sequential mode); elsewhere the
    devices already hold a window each. ``0`` ("auto") takes the most devices that divide the
    window evenly; an explicit count must be available and divide it.
    """
    strategy, per_call = solve_layout(batch)
    available = len(jax.devices())
    asked = objective_config.frame_devices
    if asked > 1 and (asked > available or frames % asked):
        raise ConfigError(
            f"terms.frame_devices = {asked}: needs that many host devices (there are "
            f"{available}; --cpu-devices) and a window length it divides (window.size = {frames})"
        )
    if strategy != "loop" or per_call > 1:
        return objective_config.replace(frame_devices=1)
    if asked == 0:
        asked = max(k for k in range(1, available + 1) if frames % k == 0)
    return objective_config.replace(frame_devices=max(asked, 1))


def _shard(tree, num_devices: int, *, replicated: bool = False):
    """Place the leading axis of every array leaf across ``num_devices`` devices (or, with
    ``replicated``, a copy of every leaf on each)."""
    mesh = Mesh(np.asarray(jax.devices()[:num_devices]), ("batch",))
    sharding = NamedSharding(mesh, PartitionSpec() if replicated else PartitionSpec("batch"))
    return jax.tree.map(lambda a: jax.device_put(a, sharding) if eqx.is_array(a) else a, tree)


def solve_tasks(
    tasks: WindowTask,
    hand: HandModel,
    weights: LossWeights,
    config: GragConfig,
    objective_config: ObjectiveConfig,
    *,
    count: int | None = None,
    object_lr_factors: tuple[float, float, float] = (1.0, 1.0, 1.0),
    hand_lr_factors: tuple[float, float] = (1.0, 1.0),
    other_hand: HandModel | None = None,
) -> tuple[WindowVariables, jax.Array]:
    """Solve a stacked batch of tasks; returns stacked variables and loss histories.

    ``other_hand``: the second hand's model of two-hand tasks (their ``y0.other_hand``,
    ``data.other_hand`` and ``other_hand_betas`` set), e.g. the left model; None for
    single-hand tasks.

    ``object_lr_factors``: the object's (rotation, translation, scale) rates times these
    (`learning_rates`; values, so another choice does not compile again); the depth map's
    scale takes the object scale's factor (both are window-wide scales a window may have to
    correct from its start). ``hand_lr_factors``: the hand's (articulation, translation)
    rates times these (both hands of a two-hand task).

    ``count``: how many leading tasks are real (the rest pad the batch to a static size, as
    `stack_tasks` does); on the CPU only those are solved. On accelerators the batch is
    sharded along its leading axis when its size is a multiple of the device count.
    """
    opt = config.optimizer
    opt_items = (
        ("solver", opt.solver),
        ("steps", config.window.steps),
        ("beta1", opt.beta1),
        ("beta2", opt.beta2),
        ("weight_decay", opt.weight_decay),
        ("lr_schedule", opt.lr_schedule),
        ("max_steps", opt.max_steps_optimistix),
        ("pose_candidates", config.window.pose_candidates),
        ("candidate_margin", config.window.candidate_margin),
        ("jump_threshold_deg", config.window.jump_threshold_deg),
        ("hold_unseen_hand", config.window.hold_unseen_hand),
    )
    like = take_rows(tasks.y0, np.asarray(0))
    rates = learning_rates(
        opt,
        like,
        object_factors=object_lr_factors,
        hand_factors=hand_lr_factors,
        depth_factor=object_lr_factors[2],
    )
    batch = int(tasks.hand_betas.shape[0])
    devices = jax.devices()
    hands = (hand, other_hand)
    objective_config = frame_split(objective_config, int(tasks.data.valid.shape[-1]), batch)
    strategy, per_call = solve_layout(batch)
    if strategy == "vmap":
        if per_call > 1:
            tasks = _shard(tasks, per_call)
        y, history = _solve_batch(tasks, hands, weights, rates, objective_config, opt_items)
        return jax.block_until_ready((y, history))
    # Padding tasks (``stack_tasks`` repeats the last one) are not solved on the CPU: their
    # results are copies of the last real task's.
    count = batch if count is None else min(max(int(count), 1), batch)
    # One program per batch size: the device count per call follows the padded size.
    outputs = []
    for c in range(0, count, per_call):
        if per_call == 1:
            one = take_rows(tasks, np.asarray(c))
            if objective_config.frame_devices > 1:
                # Frames split over the devices: the program runs on all of them.
                one = _shard(one, objective_config.frame_devices, replicated=True)
            outputs.append(_solve_single(one, hands, weights, rates, objective_config, opt_items))
        else:
            idx = np.minimum(np.arange(c, c + per_call), count - 1)
            chunk = _shard(take_rows(tasks, idx), per_call)
            outputs.append(
                _solve_per_device(
                    chunk, hands, weights, rates, objective_config, opt_items, per_call
                )
            )
    outputs = [jax.device_put(o, devices[0]) for o in outputs]
    # Row i of the batch is task i's solution; padding rows copy the last real task's.
    rows = np.minimum(np.arange(batch), count - 1)
    y, history = _gather_calls(outputs, rows, per_call > 1)
    return jax.block_until_ready((y, history))


def scale_bounds(
    config: GragConfig, object_scale: float, hand_scale: float, other_hand_scale=None
) -> ScaleBounds:
    """Clamp bounds around the sequence's *initial* scales (paper: x initialisation); the
    second hand's too when ``other_hand_scale`` is given (a two-hand sequence)."""
    dtype = jnp.result_type(float)
    other = None if other_hand_scale is None else jnp.asarray(other_hand_scale, dtype)
    return ScaleBounds.around(
        jnp.asarray(object_scale, dtype), jnp.asarray(hand_scale, dtype), config.optimizer, other
    )
