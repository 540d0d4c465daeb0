"""How JAX sees the host: the number of CPU devices a process splits its cores into."""

from __future__ import annotations

__all__ = ["use_cpu_devices"]


def use_cpu_devices(count: int) -> None:
    """Split the host CPU into ``count`` JAX devices (call before any JAX computation).

    A batch of windows (parallel mode, or several sequences) is then dealt out over them
    window by window, so independent windows run side by side, one per core, instead of
    sharing every small operation between the cores (README, "CPU cores").
    """
    import jax

    if count < 1:
        raise ValueError(f"cpu devices must be >= 1, got {count}")
    try:
        jax.config.update("jax_num_cpu_devices", int(count))
    except RuntimeError as err:
        raise RuntimeError(
            f"cannot split the CPU into {count} devices: JAX has already run a computation "
            "in this process; choose the device count first"
        ) from err
