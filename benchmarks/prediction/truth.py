"""The prediction benchmark's ground truth: the SAC policy (trained once, cached), and
Monte-Carlo samples of μ(·|s, a; γ) from the simulator, cached on disk by env, policy, γ."""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs import ExplorationType, set_exploration_type

from benchmarks.common.recipe_config import recipe_config
from torchrl_gamma import AnalyticReward
from torchrl_gamma.envs import ENVIRONMENTS, make_env, make_gym_env, reward_module_for
from torchrl_gamma.validation import monte_carlo_occupancy


# ------------------------------------------------------------------------------ policy
def policy_config(env: str, frames: int, run_dir: Path, tiny: bool, env_name: str | None = None):
    """The SAC recipe's configuration of the policy (``tiny``: the smoke protocol's), on the
    registered env ``env_name`` (e.g. ``env`` with a goal reward) with ``env``'s settings."""
    overrides = [
        f"env={env}",
        *([f"env.name={env_name}"] if env_name else []),
        f"collector.total_frames={frames}",
        "logger.backend=csv",
        f"logger.eval_every={max(frames // 4, 1)}",
        f"run_dir={run_dir}",
    ]
    if tiny:
        overrides += [
            "collector.init_random_frames=100",
            "collector.frames_per_batch=50",
            "replay_buffer.batch_size=32",
            "network.hidden_sizes=[32,32]",
            "logger.eval_episodes=1",
        ]
    return recipe_config("sac", overrides)


def load_policy(
    env: str,
    policy_dir: Path,
    frames: int,
    tiny: bool,
    store: Path | None = None,
    env_name: str | None = None,
):
    """The SAC recipe's actor and replay buffer for ``env``.

    With ``store``: read from ``store/<env>.pt`` when that file exists (the committed policy:
    its actor's weights, network widths and buffer, so that a later change to the recipe
    cannot change what the benchmarks evaluate); otherwise trained into ``policy_dir`` (or read
    from its checkpoint) and written there. Without: the checkpoint in ``policy_dir``, trained
    if absent.

    ``env_name``: the registered env the recipe trains on (``env``'s settings, its own reward).

    Returns ``(actor, transitions TensorDict, policy id)``; the id hashes the actor's weights
    and keys the ground-truth cache.
    """
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from recipes.sac_gmve import train
    from torchrl_gamma.recipes.builders import build_parts

    cfg = policy_config(env, frames, policy_dir, tiny, env_name)
    stored = None if store is None else Path(store) / f"{env}.pt"
    if stored is not None and stored.is_file():
        saved = torch.load(stored, weights_only=False)
        if saved["frames"] != frames:
            raise ValueError(
                f"{stored} holds a policy trained for {saved['frames']} frames, not the "
                f"{frames} asked for: pass the store's --policy-frames, or another store"
            )
        cfg.network = saved["network"]
        parts = build_parts(cfg, make_env(env_name or env), torch.device("cpu"))
        parts.actor.load_state_dict(saved["actor"])
        return parts.actor, TensorDict(saved["data"], batch_size=[saved["size"]]), _digest(parts)
    ckpt = policy_dir / "checkpoints" / "last.pt"
    if not ckpt.exists():
        print(f"training a SAC policy for {env} ({frames} frames) into {policy_dir}", flush=True)
        os.environ.setdefault("TQDM_DISABLE", "1")
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # like every Ray task: a sweep beside it keeps its cores
        try:
            train(cfg)
        finally:
            torch.set_num_threads(threads)
    state = torch.load(ckpt, weights_only=False)
    saved = state["fingerprint"]
    cfg.network = saved["network"]  # build the networks the checkpoint holds
    parts = build_parts(cfg, make_env(env_name or env), torch.device("cpu"))
    parts.sac_loss.load_state_dict(state["sac_loss"])
    rb = ReplayBuffer(storage=LazyTensorStorage(saved["replay_buffer"]["size"]))
    rb.load_state_dict(state["replay_buffer"])
    data = rb[: len(rb)]
    if stored is not None:
        stored.parent.mkdir(parents=True, exist_ok=True)
        policy = dict(env=env, frames=frames, network=saved["network"], size=len(data),
                      actor=parts.actor.state_dict(), data=data.clone().to_dict())  # fmt: skip
        torch.save(policy, stored)
    return parts.actor, data, _digest(parts)


def _digest(parts) -> str:
    digest = hashlib.sha1()
    for p in parts.actor.parameters():
        digest.update(p.detach().numpy().tobytes())
    return digest.hexdigest()[:10]


def numpy_policy(actor):
    """Batched numpy policy (stochastic: the policy the γ-models are trained for)."""

    @torch.no_grad()
    def policy(obs):
        td = TensorDict(
            observation=torch.as_tensor(obs, dtype=torch.float32), batch_size=[len(obs)]
        )
        with set_exploration_type(ExplorationType.RANDOM):
            return actor(td)["action"].numpy()

    return policy


@torch.no_grad()
def sample_actions(actor, obs: torch.Tensor) -> torch.Tensor:
    td = TensorDict(observation=obs, batch_size=obs.shape[:-1])
    with set_exploration_type(ExplorationType.RANDOM):
        return actor(td)["action"]


@torch.no_grad()
def reward_pi(reward, actor, obs: torch.Tensor) -> torch.Tensor:
    """r_π(x) = r(x, a), a ~ π(x) (one action per state)."""
    td = TensorDict(observation=obs, action=sample_actions(actor, obs), batch_size=obs.shape[:-1])
    return reward(td)["reward"].reshape(obs.shape[:-1])


def prediction_reward(env: str):
    """The reward of the value metric: the env's analytic reward, or for Reacher its own
    formula r(x, a) = −‖fingertip − target‖(x) − 0.1 ‖a‖², read as a reward of the departure
    state x (Reacher-v5 pays it on the state arrived at; the metric needs a reward of the
    state γ-models predict, and any such reward measures value prediction alike — this one is
    for the benchmark, not for control, where Reacher uses the learned reward)."""
    if env == "reacher":
        return AnalyticReward(lambda o, a: -o[..., 8:10].norm(dim=-1) - 0.1 * a.pow(2).sum(-1))
    return reward_module_for(env)


def start_order(data, seed: int) -> torch.Tensor:
    """The buffer's transitions in the order start pairs are drawn from (a permutation seeded
    by ``seed``): the first ``--starts`` are the reported starts, the next ``--val-starts`` the
    validation ones — one function, so that every script scores the same starts."""
    return torch.randperm(len(data), generator=torch.Generator().manual_seed(seed))


# --------------------------------------------------------------------------- ground truth
def _save_atomic(path: Path, array) -> None:
    """``np.save`` through a temporary file: concurrent runs never read a half-written cache."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npy")
    np.save(tmp, array)
    os.replace(tmp, path)


def ground_truth(env, actor, policy_id, obs, act, gamma, num_samples, cache: Path, seed=0):
    """Monte-Carlo samples ``[K, N, obs_dim]`` of μ(·|s, a; γ), cached by env/policy/γ/starts."""
    starts = hashlib.sha1(obs.numpy().tobytes() + act.numpy().tobytes()).hexdigest()[:8]
    path = cache / f"{env}_{policy_id}_{starts}_g{gamma}_N{num_samples}_s{seed}.npy"
    if path.exists():
        return np.load(path)
    to_state = ENVIRONMENTS[env].state_from_observation
    t0 = time.perf_counter()
    torch.manual_seed(seed)
    samples = monte_carlo_occupancy(
        lambda: make_gym_env(env),
        numpy_policy(actor),
        to_state(obs.double().numpy()),
        act.numpy(),
        gamma,
        num_samples,
        seed=seed,
    )
    _save_atomic(path, samples)
    print(f"  ground truth {env} γ={gamma}: {time.perf_counter() - t0:.0f} s", flush=True)
    return samples


# ------------------------------------------------------------------ the metrics' sampling floor
FLOOR_MODEL = "monte_carlo"  # its name in the outputs
FLOOR_SEED = 1  # the reported ground truth is simulated with seed 0


class EmpiricalOccupancy:
    """A second, independent set of exact samples of μ(·|s, a; γ), scored like a γ-model.

    A perfect γ-model is no closer to N ground-truth samples than another N exact samples
    are, so this "model"'s metrics are each metric's sampling floor: the EMD between two
    exact N-sample sets is > 0 and grows with the dimension (for N = 512 standard normal
    samples ≈ 0.43 in 3-D, 1.2 in 6-D, 2.1 in 10-D), while the energy distance (unbiased) and
    the value MSE (≈ 2 s.e.² of the Monte-Carlo value) stay small. ``samples`` ``[K, N, D]``
    are for the K starts in order; ``sample(obs, act, n)`` returns the first ``n`` of them.
    """

    has_log_prob = False

    def __init__(self, samples):
        self.samples = torch.as_tensor(np.asarray(samples), dtype=torch.float32)
        if self.samples.ndim != 3:
            raise ValueError(
                f"samples must be [K starts, N samples, obs_dim], got shape "
                f"{tuple(self.samples.shape)}"
            )

    def eval(self):
        return self

    def sample(self, observation, action, num_samples: int) -> torch.Tensor:
        k, n = self.samples.shape[:2]
        if len(observation) != k or num_samples > n:
            raise ValueError(
                f"this empirical occupancy holds {n} samples for each of {k} starts; asked for "
                f"{num_samples} samples for {len(observation)} starts (score it on the starts "
                "its samples were simulated from)"
            )
        return self.samples[:, :num_samples].transpose(0, 1)  # [n, K, D], like a γ-model
