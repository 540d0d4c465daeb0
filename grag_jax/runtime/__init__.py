"""Process-wide JAX settings that every command shares: host devices, the compile cache and the
programs stored beside it (traced once, loaded by later runs); the C heap's free memory handed
back between windows; and a count of JAX traces, to check that a run reuses its compiled
programs.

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
from ._heap import HeapTrimmer, trim_heap
from ._program_store import (
    PROGRAM_DIR,
    PROGRAM_STORE_ENV,
    program_store_folder,
    stored_program_call,
)
from ._traces import TRACE_EVENT, count_traces

__all__ = [
    "COMPILE_CACHE_ENV",
    "COMPILE_CACHE_MAX_MB_ENV",
    "CompileCacheError",
    "HeapTrimmer",
    "PROGRAM_DIR",
    "PROGRAM_STORE_ENV",
    "TRACE_EVENT",
    "compile_cache_folder",
    "count_traces",
    "program_store_folder",
    "stored_program_call",
    "trim_heap",
    "use_compile_cache",
    "use_cpu_devices",
]
