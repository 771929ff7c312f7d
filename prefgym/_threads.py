"""Thread limits: prefgym's array blocks are small, so threaded BLAS only adds contention."""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from typing import Any, TypeVar

_Function = TypeVar("_Function", bound=Callable[..., Any])
_state = threading.local()
_controller: list[Any] = []  # the ThreadpoolController, made on first use (it inspects libraries)


def one_blas_thread(function: _Function) -> _Function:
    """Run ``function`` with one BLAS thread, then restore the previous limits.

    For the hot paths built of small products (belief updates, query selection): threaded
    OpenBLAS only adds contention there, e.g. a ParticleBelief update with resampling took
    41–101 ms against 16–53 ms with one thread while another process ran (``prefgym bench
    speed``'s ``threads`` record). Nested calls cost nothing; the outermost one about 25 µs.
    """
    @functools.wraps(function)
    def limited(*args: Any, **kwargs: Any) -> Any:
        if getattr(_state, "depth", 0):
            return function(*args, **kwargs)
        if not _controller:
            from threadpoolctl import ThreadpoolController

            _controller.append(ThreadpoolController())
        _state.depth = 1
        try:
            with _controller[0].limit(limits=1, user_api="blas"):
                return function(*args, **kwargs)
        finally:
            _state.depth = 0

    return limited  # type: ignore[return-value]


def limit_threads() -> None:
    """Use one BLAS/OpenMP thread in this process (and torch, if it is loaded).

    With several processes on a few cores (``prefgym compare --workers``, vectorised envs,
    a shared machine) OpenBLAS's own threads fight over the cores and a 200 × 1000 product
    can take 30 ms instead of 0.1 ms. The ``prefgym`` command calls this itself; call it in
    your own scripts for the same speed.
    """
    import sys

    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)
