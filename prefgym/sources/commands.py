"""``prefgym build-pool`` and ``prefgym render`` (trajectory sources)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from prefgym._argtypes import add_deprecated, at_least, path_text, positive_count
from prefgym._backends import add_backend_arguments
from prefgym._files import check_writable, unwritable
from prefgym.sources.domains import DOMAIN_NAMES
from prefgym.trajectories import npz_path


def _build(args: argparse.Namespace) -> None:
    from prefgym.sources.build import build_pool

    if args.output is not None and Path(args.output).is_dir():  # else saved beside it, as DIR.npz
        raise ValueError(f"output: {args.output!r} is a folder; expected a file name")
    output = npz_path(args.output or args.domain)  # the file the pool is saved as
    if not output.parent.is_dir():  # before the rollouts, not after
        raise ValueError(f"output: cannot write {str(output)!r}: no folder "
                         f"{str(output.parent)!r}")
    if output.is_dir():
        raise ValueError(f"output: {str(output)!r} is a folder; expected a file name")
    check_writable(output.parent, "output")
    start = time.perf_counter()
    pool = build_pool(args.domain, n=args.pool_size, horizon=args.horizon, seed=args.seed,
                      workers=args.workers, progress=not args.quiet, cache=not args.no_cache,
                      store_actions=args.store_actions, backend=args.backend,
                      ray_address=args.ray_address)
    try:
        path = pool.save(output)
    except OSError as error:
        raise unwritable(output, "output", error, folder=False) from None
    print(f"{path}: {len(pool)} trajectories × {pool.dim} features "
          f"({', '.join(pool.feature_names)}), {path.stat().st_size / 1024:.0f} KB, "
          f"{time.perf_counter() - start:.1f} s")


def _render(args: argparse.Namespace) -> None:
    from prefgym.sources.pools import resolve_pool
    from prefgym.sources.replay import render_clip

    pool = resolve_pool(args.pool)
    if not -len(pool) <= args.index < len(pool):
        raise ValueError(f"index: {args.index} is out of range for a pool of {len(pool)}")
    start = time.perf_counter()  # render_clip names every missing extra before any work
    path, frames = render_clip(pool.metadata[args.index], args.output, fps=args.fps,
                               stride=args.stride, size=args.size)
    print(f"{path}: {frames} frames, {time.perf_counter() - start:.1f} s")


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Add the source commands to the ``prefgym`` sub-command parser."""
    build = commands.add_parser(
        "build-pool", help="roll out a simulator into a trajectory pool (.npz)",
        description="Roll out N trajectories of a built-in domain with its behaviour mix and "
                    "save the standardised pool. The work is done in shards, each kept in the "
                    "cache as soon as it is finished: run the same command again after a kill "
                    "and it goes on where it stopped. The pool does not depend on --workers, "
                    "--backend or being resumed. Domains: " + ", ".join(DOMAIN_NAMES))
    build.add_argument("domain", help="one of: " + ", ".join(DOMAIN_NAMES))
    build.add_argument("--pool-size", "--size", type=positive_count, default=1000, metavar="N",
                       help="trajectories")
    add_deprecated(build, "--n", "--pool-size")
    build.add_argument("--horizon", type=positive_count, default=None, metavar="T",
                       help="steps per trajectory (default: the domain's)")
    build.add_argument("--seed", type=at_least(0), default=0, metavar="S", help="pool seed")
    build.add_argument("--workers", type=positive_count, default=1, metavar="W",
                       help="local processes (with --backend ray: the CPUs of a Ray instance "
                       "started here)")
    add_backend_arguments(build)
    build.add_argument("-o", "--output", type=path_text, default=None, metavar="FILE",
                       help="output file (default: <domain>.npz)")
    build.add_argument("--store-actions", action="store_true",
                       help="also store every action in the records (large files)")
    build.add_argument("--no-cache", action="store_true",
                       help="ignore the on-disk cache (nothing kept: a killed build starts over)")
    build.add_argument("--quiet", action="store_true", help="no progress bar")
    build.set_defaults(run=_build, error_names={"n": "pool_size"})

    render = commands.add_parser(
        "render", help="replay one trajectory of a pool and save it as a GIF or MP4",
        description="Replay trajectory INDEX of a pool (a bundled pool name, an env id such as "
                    "prefgym/Driver-v0, or a .npz file) and write its frames (GIF with Pillow, "
                    "MP4 with imageio-ffmpeg).")
    render.add_argument("pool", help="bundled pool name, prefgym/<Name>-v0 id or .npz path")
    render.add_argument("index", type=at_least(0), help="trajectory index in the pool")
    render.add_argument("-o", "--output", type=path_text, required=True, metavar="FILE",
                        help="clip file (.gif or .mp4)")
    render.add_argument("--fps", type=positive_count, default=15,
                        help="frames per second")
    render.add_argument("--stride", type=positive_count, default=1,
                        help="keep every STRIDE-th frame and the last (1: all)")
    render.add_argument("--frame-size", dest="size", type=at_least(16), default=None,
                        metavar="PIXELS",
                        help="at most about PIXELS×PIXELS (default: the env's own size)")
    add_deprecated(render, "--size", "--frame-size")  # build-pool's --size counts trajectories
    render.set_defaults(run=_render, error_names={"path": "output"})
