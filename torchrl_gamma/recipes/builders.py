"""The recipes' networks, losses and trainers, each from plain arguments; :func:`build_parts`
is the one place that reads the configuration to assemble them."""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, ValueEstimators

from torchrl_gamma.envs import ENVIRONMENTS, reward_module_for
from torchrl_gamma.modules import (
    ClampedGammaModel,
    FlowGammaModel,
    FlowMatchingGammaModel,
    GammaModelModule,
    GANGammaModel,
    GaussianGammaModel,
    RewardModel,
    RewardModelLoss,
)
from torchrl_gamma.objectives import (
    DiscountSchedule,
    GammaModelLoss,
    GammaModelTrainer,
    LazyTD0SACLoss,
)
from torchrl_gamma.objectives.updates import ForeachSoftUpdate, make_adam
from torchrl_gamma.recipes.config import horizon_weighting
from torchrl_gamma.recipes.guard import NonFiniteGuard
from torchrl_gamma.recipes.nstep import use_nstep_targets, use_one_step_pairs
from torchrl_gamma.validation import SimulatorGammaModel
from torchrl_gamma.value import GammaMVEEstimator

__all__ = [
    "GAMMA_MODEL_CLASSES",
    "GAMMA_MODEL_KEYS",
    "Parts",
    "build_parts",
    "expansion_model",
    "make_estimator",
    "make_gamma_model",
    "make_gamma_trainer",
    "make_sac",
]


def make_sac(
    env,
    *,
    hidden_sizes,
    alpha_init: float,
    loss_function: str,
    gamma: float,
    device: torch.device,
    lazy_td0: bool = False,
) -> tuple[SACLoss, ProbabilisticActor]:
    """TorchRL's SAC for ``env``: a tanh-Gaussian actor and two critics, ReLU MLPs of
    ``hidden_sizes``, TD(0) targets at discount ``gamma`` (γ̃). ``lazy_td0``: the loss is a
    :class:`~torchrl_gamma.objectives.LazyTD0SACLoss` (for γ-MVE targets: the same losses,
    without the TD(0) bootstrap the estimator does not read)."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_spec = env.action_spec
    act_dim = act_spec.shape[-1]
    hidden = list(hidden_sizes)
    actor_net = torch.nn.Sequential(
        MLP(
            in_features=obs_dim,
            out_features=2 * act_dim,
            num_cells=hidden,
            activation_class=torch.nn.ReLU,
        ),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0", scale_lb=1e-4),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, ["observation"], ["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=act_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": act_spec.space.low, "high": act_spec.space.high},
        return_log_prob=False,
    ).to(device)
    qvalue = ValueOperator(
        MLP(
            in_features=obs_dim + act_dim,
            out_features=1,
            num_cells=hidden,
            activation_class=torch.nn.ReLU,
        ),
        in_keys=["observation", "action"],
    ).to(device)
    loss = (LazyTD0SACLoss if lazy_td0 else SACLoss)(
        actor,
        qvalue,
        num_qvalue_nets=2,
        action_spec=act_spec,
        alpha_init=alpha_init,
        loss_function=loss_function,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss.to(device), actor


GAMMA_MODEL_CLASSES = {
    "flow": FlowGammaModel,
    "flow_matching": FlowMatchingGammaModel,
    "gan": GANGammaModel,
    "gaussian": GaussianGammaModel,
}
# the gamma_model.* keys that are the γ-model's constructor arguments (the family's own: a
# group's YAML has those of its class)
GAMMA_MODEL_KEYS = (
    "hidden_sizes",
    "delta",
    "num_layers",
    "num_bins",
    "num_steps",
    "method",
    "noise_dim",
)


def make_gamma_model(kind: str, obs_dim: int, act_dim: int, **options) -> GammaModelModule:
    """A γ-model of family ``kind`` (``flow``, ``flow_matching``, ``gan`` or ``gaussian``:
    :data:`GAMMA_MODEL_CLASSES`) with the family's constructor ``options`` (e.g. ``num_layers``
    for a flow); an option not given takes the class's default. Options of
    :data:`GAMMA_MODEL_KEYS` that this family does not take are ignored (an override such as
    ``++gamma_model.num_layers=2`` may be shared by runs of every family)."""
    if kind not in GAMMA_MODEL_CLASSES:
        raise ValueError(f"unknown γ-model family {kind!r}: flow, flow_matching, gan or gaussian")
    cls = GAMMA_MODEL_CLASSES[kind]
    taken = inspect.signature(cls).parameters
    options = {k: v for k, v in options.items() if k in taken or k not in GAMMA_MODEL_KEYS}
    if "hidden_sizes" in options:
        options["hidden_sizes"] = tuple(options["hidden_sizes"])
    return cls(obs_dim, act_dim, validate_args=False, **options)


def make_gamma_trainer(
    model: GammaModelModule,
    actor,
    *,
    model_gamma: float,
    objective: str,
    sigma: float,
    num_samples: int,
    lr: float,
    tau: float,
    burn_in_model_gamma: float,
    burn_in_steps: int,
    ramp_steps: int,
    gan: bool = False,
    device: torch.device | None = None,
) -> tuple[GammaModelLoss, GammaModelTrainer]:
    """Generative TD for ``model`` on-policy (a' ~ ``actor``), its discount ramped from
    ``burn_in_model_gamma`` to ``model_gamma`` (:class:`DiscountSchedule`); Adam betas (0.5, 0.9)
    for a GAN, (0.9, 0.999) otherwise."""
    loss = GammaModelLoss(
        model,
        actor_network=actor,
        model_gamma=model_gamma,
        objective=objective,
        sigma=sigma,
        num_samples=num_samples,
    ).to(device)
    schedule = DiscountSchedule(
        loss,
        start=burn_in_model_gamma,
        end=model_gamma,
        burn_in_steps=burn_in_steps,
        ramp_steps=ramp_steps,
    )
    betas = (0.5, 0.9) if gan else (0.9, 0.999)
    return loss, GammaModelTrainer(loss, lr=lr, betas=betas, tau=tau, schedule=schedule)


def expansion_model(model: GammaModelModule, env, angle_pairs=()) -> GammaModelModule:
    """``model`` as the value expansion samples it: projected into ``env``'s observation box
    and its (cos, sin) ``angle_pairs`` onto the unit circle (:class:`ClampedGammaModel`).
    Training sees the unclamped model (a clamp has no density)."""
    space = env.observation_spec["observation"].space
    return ClampedGammaModel(
        model,
        low=torch.as_tensor(space.low, dtype=torch.float32),
        high=torch.as_tensor(space.high, dtype=torch.float32),
        angle_pairs=angle_pairs,
    ).to(next(model.parameters()).device)


def make_estimator(sac_loss: SACLoss, gamma_model, reward, **options) -> GammaMVEEstimator:
    """:meth:`GammaMVEEstimator.from_sac_loss` with the given options (``model_gamma``,
    ``horizon``, ``num_samples``, ``reward_convention``, ``gamma``, ``horizon_weighting``)."""
    return GammaMVEEstimator.from_sac_loss(
        sac_loss, gamma_model=gamma_model, reward_network=reward, **options
    )


def _counters() -> dict:
    return {"sac_updates": 0, "gamma_updates": 0, "reward_updates": 0}


@dataclass
class Parts:
    """Everything the update step touches (and the checkpoint holds)."""

    sac_loss: SACLoss
    actor: ProbabilisticActor
    sac_optimizer: torch.optim.Optimizer
    sac_target_updater: ForeachSoftUpdate
    gamma_loss: GammaModelLoss | None = None
    gamma_trainer: GammaModelTrainer | None = None
    reward_loss: RewardModelLoss | None = None
    reward_optimizer: torch.optim.Optimizer | None = None
    # gmve.oracle_diagnostic: the same estimator on an exact (simulated) γ-model
    oracle_estimator: GammaMVEEstimator | None = None
    counters: dict = field(default_factory=_counters)
    # watches the losses every update and the state every round (build_parts sets it up)
    guard: NonFiniteGuard = field(default_factory=lambda: NonFiniteGuard({}, {}))

    @property
    def estimator(self) -> GammaMVEEstimator | None:
        """The γ-MVE estimator SAC's loss uses (``None`` for the SAC baseline's TD(0))."""
        est = self.sac_loss.value_estimator
        return est if isinstance(est, GammaMVEEstimator) else None

    def modules(self) -> dict[str, torch.nn.Module]:
        """The trained modules by name (what the non-finite guard watches)."""
        named = {"sac": self.sac_loss, "gamma_model": self.gamma_loss, "reward": self.reward_loss}
        return {k: v for k, v in named.items() if v is not None}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Every optimiser by name."""
        named = {"sac_optimizer": self.sac_optimizer, "reward_optimizer": self.reward_optimizer}
        if self.gamma_trainer is not None:
            named["gamma_model_optimizer"] = self.gamma_trainer.optimizer
            named["discriminator_optimizer"] = self.gamma_trainer.discriminator_optimizer
        return {k: v for k, v in named.items() if v is not None}

    def state_dict(self) -> dict:
        """Networks, targets, optimisers, α, counters: what a checkpoint holds of them (the
        checkpoint's own top-level entries, as the recipes have always written them)."""
        state = {
            "counters": dict(self.counters),
            "sac_loss": self.sac_loss.state_dict(),
            "sac_optimizer": self.sac_optimizer.state_dict(),
        }
        if self.gamma_loss is not None:
            state["gamma_loss"] = self.gamma_loss.state_dict()
            state["gamma_trainer"] = self.gamma_trainer.state_dict()
        if self.reward_loss is not None:
            state["reward_loss"] = self.reward_loss.state_dict()
            state["reward_optimizer"] = self.reward_optimizer.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        """Restore what :meth:`state_dict` saved. The learning rates stay this run's own (its
        configuration's), not the checkpoint's: a run that diverged resumes with the fix."""
        lrs = [(g, g["lr"]) for opt in self.optimizers().values() for g in opt.param_groups]
        self.sac_loss.load_state_dict(state["sac_loss"])
        self.sac_optimizer.load_state_dict(state["sac_optimizer"])
        self.counters.update(state["counters"])
        if self.gamma_loss is not None:
            self.gamma_loss.load_state_dict(state["gamma_loss"])
            self.gamma_trainer.load_state_dict(state["gamma_trainer"])
        if self.reward_loss is not None:
            self.reward_loss.load_state_dict(state["reward_loss"])
            self.reward_optimizer.load_state_dict(state["reward_optimizer"])
        groups = [g for opt in self.optimizers().values() for g in opt.param_groups]
        for group, (_, lr) in zip(groups, lrs, strict=True):
            group["lr"] = lr


def build_parts(cfg, env, device: torch.device) -> Parts:
    """SAC, and for ``value_target=gmve`` the γ-model, its trainer, the reward model and the
    γ-MVE estimator, from the recipe's configuration (``recipes/config/sac_gmve.yaml``), with
    the guard that stops the run at a non-finite loss or state."""
    parts = _build_parts(cfg, env, device)
    lrs = f"optim.lr={cfg.optim.lr}"
    if parts.gamma_loss is not None:
        lrs += f", gamma_model.lr={cfg.gamma_model.lr}"
    parts.guard = NonFiniteGuard(
        parts.modules(),
        parts.optimizers(),
        hint=f"a learning rate may be too large ({lrs}); lower it and rerun, or resume=true "
        "from the last checkpoint (written before this, with finite state)",
    )
    return parts


def _build_parts(cfg, env, device: torch.device) -> Parts:
    sac_loss, actor = make_sac(
        env,
        hidden_sizes=cfg.network.hidden_sizes,
        alpha_init=cfg.optim.alpha_init,
        loss_function=cfg.optim.loss_function,
        gamma=cfg.optim.gamma,
        device=device,
        lazy_td0=cfg.value_target == "gmve",
    )
    if cfg.optim.nstep > 1:  # the buffer stores n-step windows (recipes.nstep)
        use_nstep_targets(sac_loss)
    optimizer = make_adam(sac_loss.parameters(), lr=cfg.optim.lr)
    parts = Parts(sac_loss, actor, optimizer, ForeachSoftUpdate(sac_loss, tau=cfg.optim.tau))
    if cfg.value_target == "td0":
        return parts
    gm, gv = cfg.gamma_model, cfg.gmve
    estimator_options = dict(
        model_gamma=gv.model_gamma,
        horizon=gv.horizon,
        num_samples=gv.num_samples,
        reward_convention=gv.reward_convention,
        gamma=cfg.optim.gamma,
        horizon_weighting=horizon_weighting(gv.horizon_weighting),
    )
    if gm.type == "simulator":  # the oracle: exact samples under the live actor, no training
        oracle = SimulatorGammaModel(cfg.env.name, actor, gv.model_gamma)
        est = make_estimator(sac_loss, oracle, reward_module_for(cfg.env.name), **estimator_options)
        sac_loss.make_value_estimator(est)
        return parts
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    options = {k: gm[k] for k in GAMMA_MODEL_KEYS if k in gm}
    model = make_gamma_model(gm.type, obs_dim, act_dim, **options).to(device)
    parts.gamma_loss, parts.gamma_trainer = make_gamma_trainer(
        model,
        actor,
        model_gamma=gv.model_gamma,
        objective=gm.objective,
        sigma=gm.sigma,
        num_samples=gm.num_samples,
        lr=gm.lr,
        tau=gm.tau,
        burn_in_model_gamma=gm.burn_in_model_gamma,
        burn_in_steps=gm.burn_in_steps,
        ramp_steps=gm.ramp_steps,
        gan=gm.type == "gan",
        device=device,
    )
    if gv.reward == "learned":
        reward = RewardModel(obs_dim, act_dim, hidden_sizes=tuple(cfg.network.hidden_sizes))
        parts.reward_loss = RewardModelLoss(reward.to(device))
        parts.reward_optimizer = make_adam(parts.reward_loss.parameters(), lr=gv.reward_lr)
    else:
        reward = reward_module_for(cfg.env.name)
    if cfg.optim.nstep > 1:  # the critics read n-step windows, the models one-step pairs
        use_one_step_pairs(parts.gamma_loss, parts.reward_loss)
    sampled = model
    if gv.clamp_to_observation_spec:
        sampled = expansion_model(model, env, ENVIRONMENTS[cfg.env.name].angle_pairs)
    sac_loss.make_value_estimator(make_estimator(sac_loss, sampled, reward, **estimator_options))
    if gv.oracle_diagnostic:
        oracle = SimulatorGammaModel(cfg.env.name, actor, gv.model_gamma)
        parts.oracle_estimator = make_estimator(sac_loss, oracle, reward, **estimator_options)
    return parts
