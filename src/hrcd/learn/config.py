"""Training configuration: one documented field each, the paper's Table 6 where it has a
value. What each setting does, and why a default differs from Table 6: docs/learning.md,
"Every setting"; the measurements behind them: docs/results.md."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from functools import cache
from types import UnionType
from typing import Annotated, Any, Literal, Union, get_args, get_origin, get_type_hints

import annotated_types as at
from pydantic import ConfigDict, Field, TypeAdapter, ValidationError

from hrcd.basics.algorithms import ALGOS, algorithm
from hrcd.basics.limits import MAX_EPISODES, MAX_SAMPLES, MAX_SECONDS, MAX_SEED
from hrcd.basics.recipes import recipe
from hrcd.env.options import EnvOptions

__all__ = [
    "ALGOS",
    "ARCHITECTURE",
    "EPISODES",
    "REFERENCE_TASKS",
    "RETURN_DEFINITION",
    "TEAM_PLAN_SAMPLES",
    "TrainConfig",
    "budget_scale",
    "check_override",
    "epsilon_at",
    "obs_options",
    "parse_overrides",
    "run_budget",
    "setting_range",
    "with_recipe",
]

MAX_STEPS = 1_000_000
"""An episode's step limit."""
MAX_BATCH = 4096
"""Episodes of one update or one collection (``batch_size``, ``num_envs``)."""
MAX_BUFFER = 1_000_000
"""Episodes kept in replay (the memory check bounds it further by the product)."""
MAX_UPDATES = 1000
MAX_WEIGHT = 1e6
"""Weights, scales and margins: larger ones overflow float32 Q-values and gradients."""
Width = Annotated[int, Field(ge=1, le=1024)]
"""A network's hidden size."""
Fraction = Annotated[float, Field(ge=0, le=1)]
_STRICT = ConfigDict(strict=True, allow_inf_nan=False)
"""As product files: no bool for a number, no "1" for 1, finite floats."""

REFERENCE_TASKS = 10
"""The paper module's size. The episode budget, ε schedule and evaluation interval were set
on it (Table 6 and docs/learning.md); for a larger product they grow with its task count."""
EPISODES, EPSILON_ANNEAL_EPISODES, EVAL_INTERVAL = 4000, 2000, 16
"""Those three at the reference size."""
MAX_BUDGET_FACTOR = 100.0
"""The largest ``budget_factor`` a config accepts."""
TEAM_PLAN_SAMPLES = 64
"""A run on a product with more than two agents reads its plans from this many rollouts
unless its config or recipe says otherwise (``plan_samples``): with greedy decoding alone
an agent idle in the first good plans stays idle (docs/results.md, "Learning with a team")."""
FAILURE_BUDGET = 2
"""A run asked for with a failure scale (``hrcd train --fail-scale``, ``hrcd.learn.train(...,
fail_scale=K)``) defaults to this many times the episodes and ε schedule of one without:
what the paper module needed at K = 4 (docs/learning.md). Setting ``train_failures`` alone
keeps the usual budget."""
BUDGET_FIELDS = ("episodes", "epsilon_anneal_episodes", "eval_interval")
"""The TrainConfig fields that default to a product-derived value, and TrainSetup holds."""
ARCHITECTURE = (
    "rnn",
    "hidden_dim",
    "obs",
    "mixer",
    "mixing_embed_dim",
    "hypernet_layers",
    "hypernet_embed",
)
"""The TrainConfig fields that shape the networks: a run started from a policy's weights
takes them from the policy (its algorithm is the caller's; a mismatch is refused when the
weights are loaded)."""
RETURN_DEFINITION = ("shaping", "shaping_lag", "shaping_walk", "timeout_charge", "refund_walking")
"""The TrainConfig fields that define the return the Q-values estimate (with the reward
scale): a run started from a policy's weights takes them from the policy too, or its first
updates would pull every value towards another target."""
DEMONSTRATION_REACH = 4
"""A walked demonstration may take up to this many default step limits; the default limit
then grows to the walk's length, so that the demonstration ends as a finished episode."""


def budget_scale(tasks: int, agents: int = 2) -> float:
    """How many reference-size products a product of ``tasks`` tasks worked by ``agents``
    agents counts for (at least one: a smaller product keeps the paper module's budget and
    stops early once at J*). Each agent beyond the pair's two adds half the budget: the
    joint action space grows fourfold with each, and an agent that is idle in every plan
    the others find first needs the longer exploration to be found useful (docs/results.md,
    "Learning with a team")."""
    return max(1.0, tasks / REFERENCE_TASKS) * max(1.0, agents / 2)


def epsilon_at(config: TrainConfig, episode: int, anneal_episodes: int) -> float:
    """PyMARL's linear ε schedule: ``epsilon_start`` to ``epsilon_finish`` over the first
    ``anneal_episodes`` episodes, then constant."""
    frac = min(1.0, episode / max(1, anneal_episodes))
    return config.epsilon_start + frac * (config.epsilon_finish - config.epsilon_start)


def obs_options(config: TrainConfig) -> EnvOptions:
    """The grid world's observation options for this config's agents: PyMARL's last action
    always, and its agent id but with ``obs="capabilities"`` (which shows what each agent is
    instead); each viewed block's features with ``features`` and ``capabilities``."""
    return EnvOptions(
        agent_id=not config.by_capability,
        last_action=True,
        task_view=config.task_view,
        capabilities=config.by_capability,
    )


def run_budget(config: TrainConfig, tasks: int, agents: int = 2) -> dict[str, int]:
    """The episode budget, ε schedule and evaluation interval of a run on a product of
    ``tasks`` tasks and ``agents`` agents: the config's where it gives them, else grown
    from the reference size."""
    size = budget_scale(tasks, agents)
    scale = size * config.budget_factor
    return {  # at least one episode, whatever a small budget_factor makes of them
        "episodes": config.episodes or max(1, round(EPISODES * scale)),
        "epsilon_anneal_episodes": (
            config.epsilon_anneal_episodes or max(1, round(EPSILON_ANNEAL_EPISODES * scale))
        ),
        # evaluated as often per episode with any budget_factor: a longer run evaluates more
        "eval_interval": config.eval_interval or round(EVAL_INTERVAL * size),
    }


@dataclass(frozen=True)
class TrainConfig:
    """What one training run does. Defaults follow the paper's Table 6 where it has a value."""

    algo: str = "qmix"
    """qmix (the paper's QMIX-HRC), vdn, iql or dqn (the paper's baseline)."""
    seed: Annotated[int, Field(ge=0, le=MAX_SEED)] = 0
    """Seeds torch, the exploration generator and the environments."""
    episodes: Annotated[int, Field(ge=1, le=MAX_EPISODES)] | None = None
    """Budget: training episodes at most. None: 4,000 per 10 tasks, at least 4,000."""
    budget_factor: Annotated[float, Field(gt=0, le=MAX_BUDGET_FACTOR)] = 1.0
    """The product-derived episode budget and ε schedule times this."""
    seconds: Annotated[float, Field(ge=0, le=MAX_SECONDS)] | None = None
    """Budget: wall seconds at most (whichever budget ends first)."""
    rnn: Literal["lstm", "gru"] = "lstm"
    """Recurrent cell of the agents (Table 6: LSTM); ignored by dqn."""
    hidden_dim: Width = 64
    """Agent hidden size (Table 6: LSTM hidden dim 64)."""
    mixing_embed_dim: Width = 32
    """QMixer embedding size (Table 6: Q-mix hidden dim 32)."""
    obs: Literal["paper", "features", "capabilities"] = "paper"
    """What an agent sees: ``paper``, ``features`` (each viewed task too), ``capabilities``."""
    mixer: Literal["hypernet", "attention"] = "hypernet"
    """QMIX's mixer: ``hypernet`` (the paper's) or ``attention`` (over task and agent entities)."""
    hypernet_layers: Annotated[int, Field(ge=1, le=2)] = 1
    """Hypernetwork depth, 1 or 2 (Table 6: 1)."""
    hypernet_embed: Width = 64
    """Hidden size of 2-layer hypernetworks."""
    gamma: Annotated[float, Field(gt=0, le=1)] | None = None
    """Discount. None: max(0.99, 1 − time_cost / (2·J*)), so that finishing beats stalling."""
    shaping: bool = True
    """Shape rewards with the potential Φ = −(admissible cost-to-go bound) (policy-invariant)."""
    shaping_lag: Annotated[float, Field(ge=0, le=MAX_WEIGHT)] = 1.0
    """Potential term per row an agent trails the first unfinished layer (× time_cost)."""
    shaping_walk: Annotated[float, Field(ge=0, le=MAX_WEIGHT)] = 0.0
    """Potential term per task not started, in walks of half the grid (× time_cost)."""
    lr: Annotated[float, Field(gt=0, le=1)] = 2e-3
    """Adam learning rate (Table 6: 0.0005)."""
    batch_size: Annotated[int, Field(ge=1, le=MAX_BATCH)] = 32
    """Episodes per update (Table 6)."""
    buffer_size: Annotated[int, Field(ge=1, le=MAX_BUFFER)] = 500
    """Episodes kept in replay (Table 6: 5,000)."""
    target_update_interval: Annotated[int, Field(ge=1, le=MAX_EPISODES)] = 8
    """Episodes between hard target-network copies (Table 6: 200)."""
    grad_clip: Annotated[float, Field(gt=0, le=MAX_WEIGHT)] = 10.0
    """Gradient norm clip."""
    td_lambda: Fraction = 0.5
    """λ of the TD(λ) targets over stored episodes (0: one-step targets)."""
    hysteresis: Fraction = 1.0
    """Weight of the TD error where the estimate is above its target (1: plain Q-learning)."""
    advantage_learning: Annotated[float, Field(ge=0, lt=1)] = 0.0
    """α of advantage learning, which widens the action gap (0: plain Q-learning)."""
    double_q: bool = True
    """Double-Q targets: argmax from the online net, value from the target net."""
    epsilon_start: Fraction = 1.0
    """ε at the start of training."""
    epsilon_finish: Fraction = 0.05
    """ε after annealing."""
    explore_moves: bool = False
    """ε's random actions stand still only where no move is available."""
    epsilon_anneal_episodes: Annotated[int, Field(ge=1, le=MAX_EPISODES)] | None = None
    """Episodes over which ε falls linearly. None: 2,000 per 10 tasks, at least 2,000."""
    num_envs: Annotated[int, Field(ge=1, le=MAX_BATCH)] = 16
    """Episodes collected at once in the vectorized env per iteration."""
    updates_per_iteration: Annotated[int, Field(ge=1, le=MAX_UPDATES)] = 8
    """Gradient updates per collected iteration (once the buffer holds a batch)."""
    eval_interval: Annotated[int, Field(ge=1, le=MAX_EPISODES)] | None = None
    """Episodes between greedy evaluations. None: 16 per 10 tasks, at least 16."""
    plan_samples: Annotated[int, Field(ge=1, le=MAX_SAMPLES)] = 1
    """Rollouts each evaluation reads its plan from (1: the greedy one, the paper's)."""
    stop_after_optimal: Annotated[int, Field(ge=0, le=MAX_EPISODES)] = 15
    """Stop after this many evaluations in a row at J* (0: never; not with failures)."""
    train_failures: bool = False
    """Train with the product's robot failures on."""
    demonstrations: Annotated[int, Field(ge=0, le=MAX_BUFFER)] = 0
    """Copies of the solver's walked optimal plan kept in replay (not pure RL; 0: none)."""
    self_imitation: Annotated[int, Field(ge=0, le=MAX_BUFFER)] = 0
    """Copies of the run's own best plan so far kept in replay (pure RL; 0: none)."""
    demonstration_margin: Annotated[float, Field(ge=0, le=MAX_WEIGHT)] = 0.0
    """DQfD's large margin on demonstrated steps (0: TD learning only)."""
    policy_average: Annotated[float, Field(ge=0, lt=1)] = 0.0
    """A run on many products: decay of the weights' moving average it evaluates (0: none)."""
    reward_scale: Annotated[float, Field(gt=0, le=MAX_WEIGHT)] | None = None
    """Rewards stored × reward_scale / J* (None: the env's own rewards)."""
    timeout_charge: bool = False
    """End a timed-out episode as terminal, charged the bound of the tasks left."""
    refund_walking: bool = False
    """Store a finished episode's return as −J of its retimed plan (not the env's return)."""
    episode_limit: Annotated[int, Field(ge=1, le=MAX_STEPS)] | None = None
    """Step limit of training episodes (None: from the optimal makespan and the grid)."""
    episode_limit_makespans: Annotated[float, Field(gt=0, le=MAX_WEIGHT)] = 2.5
    """The default step limit in optimal makespans, plus the walk across the grid."""
    use_masks: bool | None = None
    """Mask unavailable actions in acting and targets (default: all but dqn)."""
    env_backend: Literal["auto", "numpy", "numba"] = "auto"
    """The vectorized env: ``numba`` (compiled), ``numpy``, or ``auto`` (numba where installed)."""
    device: Annotated[str, Field(pattern=r"^(cpu|cuda(:[0-9]{1,2})?)$")] = "cpu"
    """Torch device: cpu, or cuda when asked and present."""
    tensorboard: bool = False
    """Also log every evaluation row as TensorBoard scalars in DIR/tb (the `tensorboard` extra)."""
    checkpoint_interval: Annotated[int, Field(ge=1, le=MAX_EPISODES)] = 200
    """Episodes between checkpoints (and always at the end)."""

    def __post_init__(self) -> None:
        # every field against its annotation's type and range, before anything is built
        for f in fields(self):
            object.__setattr__(self, f.name, check_override(f.name, getattr(self, f.name)))
        algorithm(self.algo)  # an unknown name fails here, with the choices
        if self.demonstrations >= self.buffer_size:
            raise ValueError(
                f"demonstrations must be fewer than buffer_size ({self.buffer_size}), "
                f"got {self.demonstrations}"
            )
        if self.batch_size > self.buffer_size and not algorithm(self.algo).online:
            raise ValueError(
                f"batch_size must be at most buffer_size ({self.buffer_size}): a batch is "
                f"sampled from the replay; got {self.batch_size}"
            )
        if self.demonstrations and self.self_imitation:
            raise ValueError(
                "demonstrations and self_imitation both fill the replay's pinned episodes: "
                "set one of them"
            )
        if self.self_imitation >= self.buffer_size:
            raise ValueError(
                f"self_imitation must be fewer than buffer_size ({self.buffer_size}), "
                f"got {self.self_imitation}"
            )
        if algorithm(self.algo).online and (self.demonstrations or self.self_imitation):
            raise ValueError(
                f"{self.algo} learns from each round as it comes and keeps no replay: "
                "demonstrations and self_imitation are for the replay algorithms"
            )
        if self.demonstration_margin and not (self.demonstrations or self.self_imitation):
            raise ValueError("demonstration_margin needs demonstrations or self_imitation")
        if self.refund_walking and self.train_failures:
            raise ValueError(
                "refund_walking needs the deterministic env: a plan retimed without walking "
                "has no failures (train_failures)"
            )
        if self.timeout_charge and not self.shaping:
            raise ValueError("timeout_charge needs shaping: the bound it charges is the potential")

    @property
    def stops_early(self) -> bool:
        return self.stop_after_optimal > 0 and not self.train_failures

    @property
    def masked(self) -> bool:
        return algorithm(self.algo).masked if self.use_masks is None else self.use_masks

    @property
    def task_view(self) -> bool:
        """The agents see each viewed block's features (and can act on another product)."""
        return self.obs != "paper"

    @property
    def by_capability(self) -> bool:
        """The agents are told apart by what they are, not by an id (any team)."""
        return self.obs == "capabilities"

    @property
    def recurrent(self) -> bool:
        return algorithm(self.algo).recurrent

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """The config of a stored run or policy; an unknown key is a ``ValueError``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in data if k not in known)
        if unknown:
            raise ValueError(f"'{unknown[0]}' is not a TrainConfig field")
        return cls(**data)


def with_recipe(
    base: TrainConfig, name: str, overrides: Mapping[str, Any], fine_tuning: bool = False
) -> TrainConfig:
    """``base`` with the recipe ``name``'s fields, then ``overrides``. A recipe other than
    the default is refused (``ValueError``) for a run that starts from a policy's weights
    (``fine_tuning``): such a run learns the return the policy learned, which the recipe's
    fields would redefine."""
    chosen = recipe(name)
    for key, value in overrides.items():
        check_override(key, value)  # an unknown field is named, not a TypeError
    if fine_tuning and chosen:
        raise ValueError(
            f"recipe '{name}' is for a run from random weights; a run from a policy's "
            "weights learns as the policy did (give --set overrides instead)"
        )
    return replace(base, **(chosen | dict(overrides)))


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["FIELD=VALUE", ...]`` as TrainConfig overrides; VALUE is read as JSON where it
    parses (numbers, true/false, null) and kept as text otherwise (``rnn=gru``). A value
    of the wrong type for its field is a ``ValueError`` naming the field and the type."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"'{item}': expected FIELD=VALUE with a TrainConfig field")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        try:
            out[key] = check_override(key, value)
        except ValueError as exc:
            raise ValueError(f"'{item}': {exc}") from None
    return out


def check_override(key: str, value: object) -> Any:
    """``value`` as the TrainConfig field ``key`` takes it (an int where a float is asked
    becomes a float), or a ``ValueError`` of one line naming the field, its range and the
    value. The one check behind ``TrainConfig`` itself, ``hrcd train --set`` and the
    settings of a sweep file."""
    if key == "algo" and isinstance(value, str):
        algorithm(value)  # an unknown name, with the choices
    try:
        return _adapter(key).validate_python(value)
    except ValidationError:
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise ValueError(f"{key} must be {setting_range(key)}, got {shown}") from None


def setting_range(key: str) -> str:
    """The type and range of the TrainConfig field ``key`` in words ("an integer from 1
    to 4096, or null"), as errors and docs/learning.md's table of settings give them."""
    if key in _WORDS:
        return _WORDS[key]
    return " or ".join(_describe(option) for option in _options(_hints()[key]))


_WORDS = {"algo": "one of " + ", ".join(ALGOS), "device": "cpu, cuda or cuda:N"}


@cache
def _hints() -> dict[str, Any]:
    return get_type_hints(TrainConfig, include_extras=True)


@cache
def _adapter(key: str) -> TypeAdapter[Any]:
    hints = _hints()
    if key not in hints:
        raise ValueError(f"'{key}' is not a TrainConfig field")
    return TypeAdapter(hints[key], config=_STRICT)


def _options(hint: Any) -> tuple[Any, ...]:
    return get_args(hint) if get_origin(hint) in (Union, UnionType) else (hint,)


def _describe(hint: Any) -> str:
    if hint is type(None):
        return "null"
    bounds: list[Any] = []
    if get_origin(hint) is Annotated:  # Annotated[T, Field(ge=..., le=...)]
        hint, *extras = get_args(hint)
        for extra in extras:
            bounds += getattr(extra, "metadata", [extra])
    if get_origin(hint) is Literal:
        return " or ".join(repr(a) for a in get_args(hint))
    kind = {bool: "true or false", int: "an integer", float: "a number", str: "text"}[hint]
    low = next((b for b in bounds if isinstance(b, (at.Ge, at.Gt))), None)
    high = next((b for b in bounds if isinstance(b, (at.Le, at.Lt))), None)
    if low is None or high is None:
        return kind
    if hint is int and isinstance(low, at.Ge) and isinstance(high, at.Le):
        return f"{kind} from {low.ge:,} to {high.le:,}"
    lo = ("[" if isinstance(low, at.Ge) else "(") + _num(low)
    hi = _num(high) + ("]" if isinstance(high, at.Le) else ")")
    return f"{kind} in {lo}, {hi}"


def _num(bound: Any) -> str:
    value = next(getattr(bound, k) for k in ("ge", "gt", "le", "lt") if hasattr(bound, k))
    return f"{value:g}"
