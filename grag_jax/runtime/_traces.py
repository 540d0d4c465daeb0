"""Counting JAX traces: how a caller checks that only values changed, not programs.

JAX reports every trace of a jitted function to `jax.monitoring` listeners (the event below,
with the traced function's name). A trace means a new program: a new shape, dtype or static
argument. Counting them over a piece of work is how the tests show that a stream or a second
sequence reuses what was compiled, without a counter inside the package.
"""

from __future__ import annotations

import collections
import contextlib
from collections.abc import Iterator

__all__ = ["TRACE_EVENT", "count_traces"]

#: The `jax.monitoring` duration event JAX records when it traces a jitted function.
TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"


@contextlib.contextmanager
def count_traces() -> Iterator[collections.Counter]:
    """Count the jit traces inside the ``with`` block, per traced function name.

    Yields a `collections.Counter` (``sum(counts.values())`` is the total) that fills as the
    block runs; the listener is removed on exit, also when the block raises.
    """
    import jax

    counts: collections.Counter = collections.Counter()

    def listener(event: str, duration: float, **info) -> None:
        del duration
        if event == TRACE_EVENT:
            counts[str(info.get("fun_name", "?"))] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield counts
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
