"""`GammaModelModule`: the contract every γ-model generator follows."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_gamma._checks import check_positive_int

__all__ = ["GammaModelModule"]


class GammaModelModule(TensorDictModuleBase):
    r"""Base class of γ-models μ(s_e | s, a; γ): conditional generators of future states.

    A γ-model samples the state reached after a delay Δ ~ Geom(1-γ) under a policy π,

    .. math::

        \mu(s_e \mid s_t, a_t) = (1-\gamma) \sum_{\Delta \ge 1} \gamma^{\Delta-1}
        P(s_{t+\Delta} = s_e \mid s_t, a_t, \pi).

    See Janner et al. 2020, Section 3.

    Contract (what consumers — rollouts, losses, value estimators — rely on):

    * ``sample(observation, action, num_samples=None)``: ``observation [*B, obs_dim]``,
      ``action [*B, act_dim]`` with identical leading batch dims ``*B`` (any number, including
      none). Returns ``[*B, obs_dim]``, or ``[num_samples, *B, obs_dim]`` when ``num_samples``
      is given. Samples are reparameterised (differentiable in the parameters) where the model
      allows it.
    * ``log_prob(future_observation, observation, action) -> [*B]`` or ``[S, *B]`` when the
      future observations carry a leading samples dim ``S``; only for models with a density.
      Others raise ``NotImplementedError``; ``has_log_prob`` tells which is which.
    * ``forward(td)`` reads ``in_keys`` (default ``["observation", "action"]``) and writes one
      sample per row under ``out_keys[0]`` (default ``("gamma", "observation")``).

    Extending: a new generator family subclasses this and implements ``_sample`` (and
    optionally ``_log_prob``) on flat 2-D inputs; the base class validates shapes and values
    and handles the batch dims. A subclass may instead override ``sample`` itself: everything
    that consumes a γ-model calls only ``sample`` (and ``log_prob`` for density objectives).

    Args:
        observation_dim: size of the last dim of observations (and of the samples).
        action_dim: size of the last dim of actions.
        in_keys: ``[observation_key, action_key]``.
        out_keys: ``[sample_key]``.
        validate_args: also check that every input is finite (one host sync per call, so off
            by default; shapes are always checked).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> class Jitter(GammaModelModule):  # a toy γ-model: s_e ~ N(s, 1)
        ...     def _sample(self, observation, action, num_samples):
        ...         return observation + torch.randn(num_samples, *observation.shape)
        >>> model = Jitter(observation_dim=3, action_dim=1)
        >>> model.sample(torch.zeros(5, 3), torch.zeros(5, 1), num_samples=4).shape
        torch.Size([4, 5, 3])
        >>> td = model(TensorDict(observation=torch.zeros(2, 3), action=torch.zeros(2, 1),
        ...                       batch_size=[2]))
        >>> td["gamma", "observation"].shape
        torch.Size([2, 3])
        >>> model.has_log_prob
        False
    """

    def __init__(
        self,
        observation_dim: int,
        action_dim: int,
        *,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        validate_args: bool = False,
    ) -> None:
        super().__init__()
        self.observation_dim = check_positive_int(observation_dim, "observation_dim")
        self.action_dim = check_positive_int(action_dim, "action_dim")
        in_keys = ["observation", "action"] if in_keys is None else list(in_keys)
        out_keys = [("gamma", "observation")] if out_keys is None else list(out_keys)
        if len(in_keys) != 2:
            raise ValueError(f"in_keys must be [observation_key, action_key], got {in_keys!r}")
        if len(out_keys) != 1:
            raise ValueError(f"out_keys must be [sample_key], got {out_keys!r}")
        self.in_keys = in_keys
        self.out_keys = out_keys
        self.validate_args = bool(validate_args)

    # ----------------------------------------------------------------- public API
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        observation = tensordict.get(self.in_keys[0])
        action = tensordict.get(self.in_keys[1])
        tensordict.set(self.out_keys[0], self.sample(observation, action))
        return tensordict

    def sample(
        self, observation: torch.Tensor, action: torch.Tensor, num_samples: int | None = None
    ) -> torch.Tensor:
        """Draw future observations s_e ~ μ(·|s, a); see the class docstring for shapes."""
        batch = self._check_condition(observation, action)
        n = 1 if num_samples is None else check_positive_int(num_samples, "num_samples")
        flat = self._sample(
            observation.reshape(-1, self.observation_dim),
            action.reshape(-1, self.action_dim),
            n,
        )  # [n, N, obs_dim]
        out = flat.reshape(n, *batch, self.observation_dim)
        return out[0] if num_samples is None else out

    def log_prob(
        self,
        future_observation: torch.Tensor,
        observation: torch.Tensor,
        action: torch.Tensor,
    ) -> torch.Tensor:
        """log μ(s_e | s, a) of ``future_observation [*B, D]`` or ``[S, *B, D]``."""
        if not self.has_log_prob:
            raise NotImplementedError(
                f"{type(self).__name__} has no tractable density: log_prob is not available. "
                "Use a model with a density (e.g. FlowGammaModel) for density objectives."
            )
        shape, observation, action = self._broadcast_condition(
            future_observation, observation, action
        )
        lp = self._log_prob(
            future_observation.reshape(-1, self.observation_dim),
            observation.reshape(-1, self.observation_dim),
            action.reshape(-1, self.action_dim),
        )
        return lp.reshape(shape)

    @property
    def has_log_prob(self) -> bool:
        """Whether this γ-model has a density (``log_prob`` is implemented)."""
        cls = type(self)
        return (
            cls._log_prob is not GammaModelModule._log_prob
            or cls.log_prob is not GammaModelModule.log_prob
        )

    # ------------------------------------------------------------- compilation
    #: Pure-tensor methods that ``compile_kernels`` compiles (subclasses add theirs).
    compile_methods: tuple[str, ...] = ("_sample", "_log_prob")

    def compile_kernels(self, **compile_kwargs) -> GammaModelModule:
        """``torch.compile`` this γ-model's pure-tensor kernels, in place; returns ``self``.

        The kernels are the flat methods named in ``compile_methods`` (``_sample``,
        ``_log_prob`` and, per family, e.g. the flow-matching field): tensors in, tensors out,
        no TensorDict, so dynamo captures each in one graph, and everything that calls
        ``sample`` / ``log_prob`` (losses, rollouts, the estimator, wrappers such as
        :class:`ClampedGammaModel`) runs them compiled. Validation and batch handling stay
        eager. Parameters are graph inputs: swapping in the target copy's parameters (as
        :class:`GammaModelLoss` does) reuses the graph of the same shapes and grad mode.
        Defaults: ``dynamic=False`` (one specialised graph per input shape; a training loop
        has two or three) and ``fullgraph=True`` for the built-in families. Raises dynamo's
        per-function recompile limit to at least 64 (it is shared by all instances of a class,
        so several compiled γ-models in one process would otherwise fall back to eager).

        Example:
            >>> from torchrl_gamma import GaussianGammaModel
            >>> model = GaussianGammaModel(2, 1, hidden_sizes=(8,))
            >>> model = model.compile_kernels(backend="eager")  # default backend: inductor
            >>> model.sample(torch.zeros(4, 2), torch.zeros(4, 1)).shape
            torch.Size([4, 2])
        """
        # dynamo caches compiled code per code object, with one entry per (instance, shape,
        # grad mode): with its default limit of 8, a few compiled γ-models in one process
        # would silently fall back to eager
        dynamo_config = torch._dynamo.config
        dynamo_config.recompile_limit = max(dynamo_config.recompile_limit, 64)
        kwargs = {"dynamic": False, "fullgraph": True, **compile_kwargs}
        for name in self.compile_methods:
            method = getattr(type(self), name, None)
            if method is None or method is getattr(GammaModelModule, name, None):
                continue  # not implemented by this family (e.g. no density)
            self.__dict__[name] = torch.compile(getattr(self, name), **kwargs)
        return self

    # ----------------------------------------------------------- for subclasses
    def _sample(
        self, observation: torch.Tensor, action: torch.Tensor, num_samples: int
    ) -> torch.Tensor:
        """Flat sampler: ``observation [N, obs_dim]``, ``action [N, act_dim]`` -> ``[S, N, obs_dim]``."""
        raise NotImplementedError(f"{type(self).__name__} must implement _sample or sample")

    def _log_prob(
        self, future_observation: torch.Tensor, observation: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """Flat density: all inputs ``[N, ·]`` -> ``[N]``."""
        raise NotImplementedError

    # ------------------------------------------------------------- validation
    def _check_tensor(self, x: torch.Tensor, name: str, dim: int) -> None:
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
        if x.ndim == 0 or x.shape[-1] != dim:
            raise ValueError(
                f"{name} must have shape [*batch, {dim}], got {list(x.shape)}: "
                f"this {type(self).__name__} was built for {name.split('_')[-1]} dim {dim}"
            )
        if self.validate_args and not bool(torch.isfinite(x).all()):
            raise ValueError(f"{name} contains non-finite values (nan or inf)")

    def _check_condition(self, observation: torch.Tensor, action: torch.Tensor) -> tuple:
        self._check_tensor(observation, "observation", self.observation_dim)
        self._check_tensor(action, "action", self.action_dim)
        if observation.shape[:-1] != action.shape[:-1]:
            raise ValueError(
                f"observation and action must share their batch dims, got observation "
                f"{list(observation.shape)} and action {list(action.shape)}"
            )
        return tuple(observation.shape[:-1])

    def _broadcast_condition(
        self, future_observation: torch.Tensor, observation: torch.Tensor, action: torch.Tensor
    ) -> tuple[tuple, torch.Tensor, torch.Tensor]:
        """Validate ``future [*B, D]`` or ``[S, *B, D]`` against ``(observation, action) [*B, ·]``.

        Returns the batch shape of ``future`` and the condition expanded to it.
        """
        batch = self._check_condition(observation, action)
        self._check_tensor(future_observation, "future_observation", self.observation_dim)
        shape = tuple(future_observation.shape[:-1])
        if shape != batch and shape[1:] != batch:
            raise ValueError(
                f"future_observation has batch shape {list(shape)}, expected {list(batch)} "
                f"(the observation's) or [num_samples, *{list(batch)}]"
            )
        return (
            shape,
            observation.expand(*shape, self.observation_dim),
            action.expand(*shape, self.action_dim),
        )

    def extra_repr(self) -> str:
        return (
            f"observation_dim={self.observation_dim}, action_dim={self.action_dim}, "
            f"in_keys={self.in_keys}, out_keys={self.out_keys}"
        )
