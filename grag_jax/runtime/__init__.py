"""Process-wide JAX settings that every command shares: host devices and the compile cache;
and a count of JAX traces, to check that a run reuses its compiled programs.

Both must be chosen before the first computation of a process, so the command line sets
them first; the package imports JAX only when a setting is applied.
"""

from ._compile_cache import (
    COMPILE_CACHE_ENV,
    COMPILE_CACHE_MAX_MB_ENV,
    CompileCacheError,
    compile_cache_folder,
    use_compile_cache,
)
from ._devices import use_cpu_devices
from ._traces import TRACE_EVENT, count_traces

__all__ = [
    "COMPILE_CACHE_ENV",
    "COMPILE_CACHE_MAX_MB_ENV",
    "CompileCacheError",
    "TRACE_EVENT",
    "compile_cache_folder",
    "count_traces",
    "use_compile_cache",
    "use_cpu_devices",
]
