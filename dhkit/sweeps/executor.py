"""Moved to :mod:`dhkit.parallel` (reports and sweeps both use it); this name stays for old imports."""

from dhkit.parallel import (  # noqa: F401
    CACHE_SIZE,
    CLOSE_TIMEOUT,
    CONNECT_TIMEOUT,
    Done,
    Executor,
    ExecutorError,
    default_workers,
    run_parallel,
    worker_cache,
)
