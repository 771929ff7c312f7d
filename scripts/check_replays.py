"""How closely the installed simulators replay a bundled pool's trajectories.

Replays trajectories of a bundled pool (every one by default) with its domain's feature
function and compares the replayed raw features with the recorded ones: how many are bit for
bit the same, and the largest difference, absolute and as a fraction of the pool's spread of
that feature (what :data:`prefgym.sources.replay.REPLAY_TOLERANCE` bounds). A driver
trajectory replays at ~55 steps/s, so all 1000 take about 10 minutes::

    python scripts/check_replays.py driver
    python scripts/check_replays.py halfcheetah --count 40
"""

from __future__ import annotations

import argparse

import numpy as np

from prefgym._argtypes import at_least
from prefgym.sources import BUNDLED_POOLS, load_pool
from prefgym.sources.domains import get_domain
from prefgym.sources.replay import REPLAY_TOLERANCE, replay
from prefgym.sources.versions import version_changes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pool", choices=sorted(BUNDLED_POOLS.values()),
                        help="a bundled pool's name")
    parser.add_argument("--count", type=at_least(1), default=None,
                        help="replay only the first COUNT trajectories (default: all)")
    args = parser.parse_args()
    pool = load_pool(args.pool)
    records = pool.metadata[:args.count]
    features = get_domain(records[0]["domain"]).features
    exact, gaps, spreads = 0, [], []
    for record in records:
        raw = replay(record, features)[1]  # its own feature function: no check, compared here
        difference = np.abs(raw - np.asarray(record["raw_features"]))
        exact += int(not difference.any())
        gaps.append(difference.max())
        spreads.append((difference / np.asarray(record["pool"]["scale"])).max())
    changes = version_changes(records[0]["pool"]["versions"])
    print(f"{args.pool}: {exact} of {len(records)} replayed bit for bit; largest difference "
          f"{max(gaps):.3g} ({max(spreads):.3g} of the feature's spread; the tolerance is "
          f"{REPLAY_TOLERANCE:g}); versions that differ from the record's: "
          f"{', '.join(f'{p} {old} -> {new}' for p, old, new in changes) or 'none'}")


if __name__ == "__main__":
    main()
