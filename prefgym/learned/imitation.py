"""Behaviour cloning: a learned policy started from a baseline's decisions, before PPO.

PPO from a random scorer spends most of its budget rediscovering what mutual information
already does. :func:`expert_decisions` runs a built-in baseline (any
:func:`prefgym.baselines.baseline` name) for a number of decisions in the training env and keeps
what it saw and chose; :func:`clone` fits the policy's action distribution to those choices
(cross-entropy over the legal actions). ``prefgym train --imitate NAME`` does both, then
trains with PPO from there.

For a batch (b slots, the PettingZoo view) the baseline's b picks become b decisions, one
per slot: slot j's observation carries its slot one-hot and its legal actions leave out the
picks of slots 0…j−1 — as :class:`~prefgym.learned.agent.LearnedPolicy` acts (slot by slot,
never a candidate twice).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy

from prefgym._validation import as_generator, boolean, positive_float, positive_int
from prefgym.baselines import baseline
from prefgym.envs.registration import check_env_id
from prefgym.learned import candidate_env_options


def expert_decisions(expert: str, env_id: str, env_options: dict[str, Any], decisions: int,
                     seed: int, *, agents: bool = False
                     ) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The observations, actions and legal actions of ``decisions`` decisions of
    ``expert`` in ``env_id``, in episodes seeded ``seed``, ``seed + 1``, ….

    Returns
    -------
    observations : dict of ndarray, each (n, ...)
        With ``agents``, each slot's observation with its ``"slot"`` one-hot.
    actions : ndarray of int, shape (n,)
    masks : ndarray of bool, shape (n, A)
    """
    check_env_id(env_id, "env_id")  # gymnasium's NameNotFound
    env_options = candidate_env_options(env_options)  # slates: a KeyError 'action_mask'
    decisions = positive_int(decisions, "decisions")
    seed = positive_int(seed, "seed", minimum=0)  # 'x' was "can only concatenate str"
    agents = boolean(agents, "agents")
    policy = baseline(expert)
    env = gym.make(env_id, **env_options)
    slots = env.unwrapped.batch_size if agents else 1
    rows: list[dict[str, np.ndarray]] = []
    actions: list[int] = []
    masks: list[np.ndarray] = []
    episode = 0
    while len(actions) < decisions:
        observation, _ = env.reset(seed=seed + episode)
        policy.reset(seed + episode)
        episode += 1
        done = False
        while not done and len(actions) < decisions:
            action = policy(observation, env)
            picks = np.atleast_1d(np.asarray(action, dtype=np.int64))
            legal = np.asarray(observation["action_mask"], dtype=bool)
            for slot, pick in enumerate(picks):
                if not legal[pick]:  # the expert wasted it (nothing legal left): not a lesson
                    continue
                row = dict(observation)
                if agents:
                    row["slot"] = np.eye(slots, dtype=np.float32)[slot]
                rows.append(row)
                actions.append(int(pick))
                masks.append(legal.copy())
                legal[pick] = False  # the next slot chooses among the rest
            observation, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    env.close()
    stacked = {name: np.stack([row[name] for row in rows]) for name in rows[0]}
    return stacked, np.array(actions, dtype=np.int64), np.stack(masks)


def clone(policy: MaskableActorCriticPolicy, observations: dict[str, np.ndarray],
          actions: np.ndarray, masks: np.ndarray, *, epochs: int = 10, batch_size: int = 256,
          learning_rate: float = 1e-3, seed: int = 0) -> dict[str, float]:
    """Fit ``policy``'s masked action distribution to ``actions`` (cross-entropy, Adam);
    its value head is left to PPO.

    Returns
    -------
    dict
        ``loss`` (mean negative log-likelihood of the last epoch) and ``agreement`` (the
        fraction of decisions whose most likely legal action is the expert's, after
        training).
    """
    if not isinstance(policy, MaskableActorCriticPolicy):  # was "has no attribute 'parameters'"
        raise TypeError(f"policy: expected a MaskableActorCriticPolicy, got "
                        f"{type(policy).__name__}")
    epochs = positive_int(epochs, "epochs")
    batch_size = positive_int(batch_size, "batch_size")
    # NaN and -1 were torch's "Invalid learning rate", a str a bare '<=' TypeError
    optimizer = torch.optim.Adam(policy.parameters(),
                                 lr=positive_float(learning_rate, "learning_rate"))
    generator = as_generator(seed, "seed")
    count = len(actions)
    if count == 0:  # numpy's "Mean of empty slice", then a ZeroDivisionError
        raise ValueError("actions: expected at least one decision to clone, got none")
    rows_of = {"masks": len(masks), **{f"observations[{key!r}]": len(value)
                                       for key, value in observations.items()}}
    for name, length in rows_of.items():  # a numpy broadcast error in the first batch
        if length != count:
            raise ValueError(f"{name}: expected one row per action ({count}), got {length}")
    policy.set_training_mode(True)
    losses: list[float] = []
    for _ in range(epochs):
        losses = []
        order = generator.permutation(count)
        for start in range(0, count, batch_size):
            rows = order[start:start + batch_size]
            batch, _ = policy.obs_to_tensor({k: v[rows] for k, v in observations.items()})
            _, log_prob, _ = policy.evaluate_actions(
                batch, torch.as_tensor(actions[rows]), action_masks=masks[rows])
            loss = -log_prob.mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(float(loss.detach()))
    policy.set_training_mode(False)
    hits = 0
    with torch.no_grad():
        for start in range(0, count, 4 * batch_size):
            span = slice(start, start + 4 * batch_size)
            batch, _ = policy.obs_to_tensor({k: v[span] for k, v in observations.items()})
            distribution = policy.get_distribution(batch, action_masks=masks[span])
            chosen = distribution.get_actions(deterministic=True).numpy()
            hits += int(np.sum(chosen == actions[span]))
    return {"loss": float(np.mean(losses)), "agreement": hits / count}
