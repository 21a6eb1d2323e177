"""Training configuration: one documented field each, the paper's Table 6 where it has a
value. Where a default differs from Table 6 the field says why; the measurements behind it
are in docs/learning.md."""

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
an agent idle in the first good plans stays idle (docs/teams.md)."""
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
    the others find first needs the longer exploration to be found useful (docs/teams.md)."""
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
    """qmix (recurrent agents + monotonic mixer), vdn (sum mixer), iql (recurrent, no mixer),
    dqn (feed-forward independent agents, the paper's baseline)."""
    seed: Annotated[int, Field(ge=0, le=MAX_SEED)] = 0
    """Seeds torch, the exploration generator and the environments."""
    episodes: Annotated[int, Field(ge=1, le=MAX_EPISODES)] | None = None
    """Budget: training episodes at most. None: 4,000 per 10 tasks of the product (at least
    4,000): the state space and the episodes grow with the tasks, and 4,000 is what the
    paper module needs."""
    budget_factor: Annotated[float, Field(gt=0, le=MAX_BUDGET_FACTOR)] = 1.0
    """The product-derived episode budget and ε schedule times this (an ``episodes`` or
    ``epsilon_anneal_episodes`` given stays as given; the evaluation interval does not
    change). Ours: 1.5 in the ``thorough`` recipe, where ε over 3,000 episodes instead of
    2,000 lets more seeds leave a worse plan (docs/learning.md)."""
    seconds: Annotated[float, Field(ge=0, le=MAX_SECONDS)] | None = None
    """Budget: wall seconds at most (whichever budget ends first)."""
    rnn: Literal["lstm", "gru"] = "lstm"
    """Recurrent cell of the agents (Table 6: LSTM); ignored by dqn."""
    hidden_dim: Width = 64
    """Agent hidden size (Table 6: LSTM hidden dim 64)."""
    mixing_embed_dim: Width = 32
    """QMixer embedding size (Table 6: Q-mix hidden dim 32)."""
    obs: Literal["paper", "features", "capabilities"] = "paper"
    """What an agent sees: ``paper`` (the paper's 3×3 view of cell kinds), ``features``
    (besides that, each viewed block's costs, durations, roles, failure probability, screws
    and following work, scaled within the product: an agent that can act on a product it was
    not trained on) or ``capabilities`` (the features, and in place of PyMARL's one-hot agent
    id the agent's kind and what it can do, :data:`hrcd.env.features.MEMBER_FEATURES`: the
    input no longer depends on the team's size, so one network acts for any team)."""
    mixer: Literal["hypernet", "attention"] = "hypernet"
    """QMIX's mixer: ``hypernet`` (the paper's: hypernetworks of the flat global state) or
    ``attention`` (the state as a set of task and agent entities, each agent attending over
    the tasks; no weight depends on the number of tasks). Ignored by vdn, iql and dqn."""
    hypernet_layers: Annotated[int, Field(ge=1, le=2)] = 1
    """Hypernetwork depth, 1 or 2 (Table 6: 1)."""
    hypernet_embed: Width = 64
    """Hidden size of 2-layer hypernetworks."""
    gamma: Annotated[float, Field(gt=0, le=1)] | None = None
    """Discount. None: Table 6's 0.99, raised where the product needs it so that finishing
    beats stalling: max(0.99, 1 − time_cost / (2·J*)). (Stalling forever costs
    time_cost / (1 − γ); with 0.99 that is 200 × time_cost, less than J* of many products.)"""
    shaping: bool = True
    """Shape rewards with the potential Φ = −(admissible cost-to-go bound) (policy-invariant)."""
    shaping_lag: Annotated[float, Field(ge=0, le=MAX_WEIGHT)] = 1.0
    """Potential term per row an agent trails the first unfinished layer (× time_cost)."""
    shaping_walk: Annotated[float, Field(ge=0, le=MAX_WEIGHT)] = 0.0
    """Potential term per task not started yet, in walks of half the grid's height + width
    (× time_cost): starting a task then pays at once for the walk the admissible bound
    leaves out. With ``timeout_charge`` it makes a time-out cost that walk per task left,
    so that stalling no longer beats finishing."""
    lr: Annotated[float, Field(gt=0, le=1)] = 2e-3
    """Adam learning rate. Table 6: 0.0005, which stayed at worse plans here; 0.002 with
    ``updates_per_iteration`` = 8 reaches J* as reliably as 0.001 with twice the updates."""
    batch_size: Annotated[int, Field(ge=1, le=MAX_BATCH)] = 32
    """Episodes per update (Table 6)."""
    buffer_size: Annotated[int, Field(ge=1, le=MAX_BUFFER)] = 500
    """Episodes kept in replay. Table 6: 5000, which keeps the first random episodes to the
    end of a run; the latest ~30 iterations learn faster, and their shorter episodes make
    updates cheaper."""
    target_update_interval: Annotated[int, Field(ge=1, le=MAX_EPISODES)] = 8
    """Episodes between hard target-network copies, checked after each collected iteration
    (so any value up to ``num_envs`` copies once per iteration). Table 6 says 200 (episodes,
    as in PyMARL), with which the paper module never left the manual-only plan."""
    grad_clip: Annotated[float, Field(gt=0, le=MAX_WEIGHT)] = 10.0
    """Gradient norm clip."""
    td_lambda: Fraction = 0.5
    """TD(λ) targets over the stored episodes (0: one-step targets as in the original QMIX).
    Ours: λ-returns carry a task's cost back through the episode in one update."""
    hysteresis: Fraction = 1.0
    """Weight of the squared TD error where the estimate is above its target (1: plain
    Q-learning; < 1: hysteretic, optimistic about the partner's exploration)."""
    advantage_learning: Annotated[float, Field(ge=0, lt=1)] = 0.0
    """α of advantage learning (Bellemare et al., AAAI 2016, "Increasing the Action Gap"):
    each target is lowered by α times how far the taken joint action's target value is
    below the greedy one's, which widens the gap between the best action and the others
    by 1 / (1 − α) at the fixed point without changing which is best. 0: plain Q-learning.
    Ours, off by default: aimed at the small gap between starting a task now and one step
    later, it did worse than plain targets on generated products (docs/learning.md, "Why a
    policy stalls")."""
    double_q: bool = True
    """Double-Q targets: argmax from the online net, value from the target net."""
    epsilon_start: Fraction = 1.0
    """ε at the start of training."""
    epsilon_finish: Fraction = 0.05
    """ε after annealing."""
    explore_moves: bool = False
    """ε's random actions stand still only where the agent has nothing else to do (no move
    is available); off: uniform over the available actions, standing included, as in PyMARL.
    A uniform random walk stands a quarter of its steps and covers a row of blocks slowly,
    so on a 20-task product it rarely finishes within the step limit (docs/learning.md)."""
    epsilon_anneal_episodes: Annotated[int, Field(ge=1, le=MAX_EPISODES)] | None = None
    """Episodes over which ε falls linearly. None: 2,000 per 10 tasks (at least 2,000), half
    of the default budget. Leaving a worse plan needs both agents to change at one step;
    shorter schedules lock more seeds into such a plan."""
    num_envs: Annotated[int, Field(ge=1, le=MAX_BATCH)] = 16
    """Episodes collected at once in the vectorized env per iteration."""
    updates_per_iteration: Annotated[int, Field(ge=1, le=MAX_UPDATES)] = 8
    """Gradient updates per collected iteration (once the buffer holds a batch)."""
    eval_interval: Annotated[int, Field(ge=1, le=MAX_EPISODES)] | None = None
    """Episodes between greedy evaluations of the plan. None: 16 per 10 tasks (at least 16),
    so that a default budget has some 250 evaluations at any size."""
    plan_samples: Annotated[int, Field(ge=1, le=MAX_SAMPLES)] = 1
    """Rollouts each evaluation reads the plan from: 1, the default and the paper's, is the
    greedy rollout; N > 1 keeps the best of the greedy one and N − 1 sampled near-greedily
    (``hrcd.learn.acting.greedy_rollout``), which finishes plans a greedy rollout stalls on.
    A decoding choice, not training: it changes what is read off the policy, not the
    policy, and the convergence figures then measure the sampled plan."""
    stop_after_optimal: Annotated[int, Field(ge=0, le=MAX_EPISODES)] = 15
    """Stop once the greedy plan has reached J* in this many evaluations in a row (0: never).
    Not with ``train_failures``: the greedy plan is evaluated without failures, and reaching
    J* there says nothing of how the agents handle a takeover."""
    train_failures: bool = False
    """Train with the product's robot failures on. Off by default: plans are read off the
    deterministic env, and with failures on the same budget reached J* less often."""
    demonstrations: Annotated[int, Field(ge=0, le=MAX_BUFFER)] = 0
    """Copies of the solver's optimal plan, walked through the grid world (on a DAG
    product, the better walk of it and of the best plan in level order:
    ``hrcd.env.walk.demonstration_walk``), kept in the replay for the whole run: learning
    from demonstrations, not pure RL (0, the default: pure RL). Each update then samples
    them at about demonstrations / buffer_size of its batch."""
    self_imitation: Annotated[int, Field(ge=0, le=MAX_BUFFER)] = 0
    """Copies of the run's own best plan so far — the best rollout its evaluations have read
    (``plan_samples``), walked through the grid world — kept in the replay and replaced
    whenever an evaluation reads a better one: self-imitation (Oh, Guo, Singh and Lee,
    ICML 2018), still pure RL, since nothing but the run's own episodes is learned from.
    With ``demonstration_margin`` their steps carry the margin loss too (0, the default:
    off)."""
    demonstration_margin: Annotated[float, Field(ge=0, le=MAX_WEIGHT)] = 0.0
    """With ``demonstrations`` or ``self_imitation``: DQfD's large-margin loss on the
    demonstrated steps, so that each agent's Q-value of the demonstrated action exceeds
    every other available one's by this much (0, the default: TD learning only). Without it
    the demonstrations teach the values of the actions they took and nothing of the
    others."""
    policy_average: Annotated[float, Field(ge=0, lt=1)] = 0.0
    """A run on many products (``hrcd train --products``): the policy it evaluates and
    writes is an exponential moving average of the agent's weights, updated after every
    gradient step with this decay (0, the default: the latest weights). Its greedy plans
    swing less from one evaluation to the next (docs/generalization.md). Ignored by a
    single-product run."""
    reward_scale: Annotated[float, Field(gt=0, le=MAX_WEIGHT)] | None = None
    """The learner stores each reward × reward_scale / J*, so that the optimal episode
    returns about −reward_scale whatever the product's costs (None, the default: the env's
    own rewards). A run on many products always scales (``hrcd.learn.policy.REWARD_SCALE``);
    a run that starts from such a policy's weights (``--init``) takes its scale, so that
    the Q-values it starts from are in the units it learns in."""
    timeout_charge: bool = False
    """At a time-out, end the stored episode as terminal with the admissible bound of the
    tasks left as its last cost (needs ``shaping``), instead of bootstrapping from the
    learned value of the cut-off state. Off: the paper's setting (a time-out is not
    terminal)."""
    refund_walking: bool = False
    """Store a finished episode's return as −J of its plan retimed without walking, the J a
    plan is judged by: its last step gets back what walking and waiting cost beyond that
    (off: the env's own return, J plus walking, as in the paper). Not potential-based, on
    purpose: the grid world's best episode need not walk a J* plan, since a plan a little
    above J* may walk for less; with the refund the best episodes are those of the best
    plans. But a stall then costs only its discount, and on 20-task products it did worse
    (docs/learning.md). Not with ``train_failures``: a retimed plan has no failures."""
    episode_limit: Annotated[int, Field(ge=1, le=MAX_STEPS)] | None = None
    """Step limit of training episodes (default: ``episode_limit_makespans`` × the optimal
    makespan + the grid's height + width, or the walked demonstration's length where that is
    longer)."""
    episode_limit_makespans: Annotated[float, Field(gt=0, le=MAX_WEIGHT)] = 2.5
    """The default step limit in optimal makespans, plus the walk across the grid: long
    enough to finish with walking, short enough not to spend updates on stalling."""
    use_masks: bool | None = None
    """Mask unavailable actions when acting and in targets (default: all but dqn, which like
    the paper's DQN ignores them and pays the invalid-action penalty)."""
    env_backend: Literal["auto", "numpy", "numba"] = "auto"
    """The vectorized env's implementation: the compiled kernels (numba, the ``fast`` extra)
    or the NumPy core; ``auto`` takes numba where installed. Both give identical episodes."""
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
        if self.batch_size > self.buffer_size:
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
