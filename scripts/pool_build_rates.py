"""How fast ``build_pool`` rolls out each built-in domain, on 1 and 2 local workers.

Builds a small pool of every domain (no cache, no progress bar) once per worker count, and
prints a Markdown table: trajectories/s and simulator steps/s, and how long 100,000
trajectories would take at the best rate measured. Wall time of the whole build, so it
includes starting the workers, making an env per shard, standardising and the records; each
domain's simulator is imported by an untimed 2-trajectory build first. The machine's load
average is printed before and after: other work on the machine slows the 2-worker figures
most. Run on a quiet machine for figures to quote::

    python scripts/pool_build_rates.py                       # every domain, 1 and 2 workers
    python scripts/pool_build_rates.py --domains reacher --workers 1 2 4 --sizes reacher=5000
"""

from __future__ import annotations

import argparse
import os
import time

from prefgym._argtypes import at_least
from prefgym._threads import limit_threads
from prefgym.sources import DOMAIN_NAMES, build_pool, get_domain

# about 5-10 s of rollouts in one process on the 2-core machine of docs/sources.md
SIZES = {"driver": 24, "mountaincar": 1000, "lunarlander": 600, "swimmer": 400,
         "halfcheetah": 600, "reacher": 2000, "multiwalker": 300}


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def measure(domain: str, size: int, workers: int) -> tuple[float, float]:
    """``(trajectories/s, steps/s)`` of one uncached build of ``size`` trajectories."""
    start = time.perf_counter()
    pool = build_pool(domain, n=size, workers=workers, progress=False, cache=False)
    seconds = time.perf_counter() - start
    steps = sum(record["steps"] for record in pool.metadata)
    return size / seconds, steps / seconds


def _size(text: str) -> tuple[str, int]:
    """An argparse type: ``DOMAIN=N`` → ``(DOMAIN, N)``, a built-in domain and a positive
    count."""
    domain, equals, count = text.partition("=")
    if not equals or domain not in DOMAIN_NAMES:
        raise argparse.ArgumentTypeError(f"expected DOMAIN=N, DOMAIN one of "
                                         f"{', '.join(DOMAIN_NAMES)}, got {text!r}")
    return domain, at_least(1)(count)


def _load() -> str:
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domains", nargs="+", default=list(DOMAIN_NAMES),
                        choices=DOMAIN_NAMES, metavar="NAME")
    parser.add_argument("--workers", nargs="+", type=at_least(1), default=[1, 2], metavar="W")
    parser.add_argument("--sizes", nargs="+", type=_size, default=[], metavar="DOMAIN=N",
                        help="pool size per domain (defaults: "
                        + ", ".join(f"{k}={v}" for k, v in SIZES.items()) + ")")
    args = parser.parse_args()
    sizes = {**SIZES, **dict(args.sizes)}
    limit_threads()
    print(f"{os.cpu_count()} CPUs, {_load()}\n")
    columns = " | ".join(f"{w} worker{'s' * (w > 1)}: traj/s (steps/s)" for w in args.workers)
    print(f"| domain | horizon | N | {columns} | 100,000 trajectories |")
    print("|---" * (4 + len(args.workers)) + "|")
    for domain in args.domains:
        build_pool(domain, n=2, workers=1, progress=False, cache=False)  # imports, warm-up
        horizon = get_domain(domain).horizon
        rates = [measure(domain, sizes[domain], w) for w in args.workers]
        cells = " | ".join(f"{t:,.1f} ({s:,.0f})" for t, s in rates)
        best = max(t for t, _ in rates)
        print(f"| {domain} | {horizon} | {sizes[domain]} | {cells} | "
              f"{_duration(100_000 / best)} |", flush=True)
    print(f"\n{_load()}")


if __name__ == "__main__":
    main()
