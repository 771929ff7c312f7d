"""Thread limits: prefgym's array blocks are small, so threaded BLAS only adds contention."""

from __future__ import annotations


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
