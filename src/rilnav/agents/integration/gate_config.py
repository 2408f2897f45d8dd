"""The gate fit's settings (`GateConfig`) and what a fit reports (`GateLog`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from rilnav.agents.base.needs import FLOAT, played_need
from rilnav.agents.base.networks import check_hidden
from rilnav.agents.integration.branching import CHUNK
from rilnav.checks import require_ints, require_numbers
from rilnav.memory import Need
from rilnav.worlds import World

GATE_METHODS = ("counterfactual", "cem")


@dataclass(frozen=True)
class GateConfig:
    """Gate-fitting hyper-parameters; invalid values raise `ValueError` naming the field."""

    section = "gate"  # (not a field: the kind of part `--set gate.FIELD` and `[algorithm.gate]` set)

    temperature: float = 0.05
    """tau of softmax(Q / tau): Q-values of neighbouring actions differ by a few hundredths here."""
    method: str = "counterfactual"
    """"counterfactual" (labels from both actions' returns, `gate_counterfactual`) or "cem" (search on the
    greedy return)."""
    hidden: tuple[int, ...] = ()
    """The gate's hidden widths: empty, the paper's linear gate on [h_rl; h_il]; e.g. [32], a small MLP that also
    reads RL's Q-advantage and IL's confidence (`gate.VALUE_INPUTS`), fitted by counterfactual training only."""
    rounds: int = 3
    """Counterfactual: rounds of labelling the states the current gate visits, then refitting."""
    states: int = 2000
    """Counterfactual: disagreement states labelled per round (a random sample of those visited)."""
    rollouts: int = 8
    """Counterfactual: re-seeded rollouts per action and state (paired across the two actions)."""
    l2: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
    """Counterfactual: the L2 strengths tried each round; the one whose gate has the best greedy return on the
    fitting maps is kept."""
    generations: int = 6
    """CEM rounds."""
    population: int = 16
    """Candidates (z, b) scored per round; the best so far and the current mean are always two of them."""
    elites: int = 4
    """Best candidates that set the next round's mean and spread."""
    directions: int = 4
    """Principal directions of the gate's input that W is searched in (16 overfitted the fitting maps)."""
    initial_std: float = 0.25
    """Starting spread of each z coordinate (1 moves w's logit by one standard deviation of a direction)."""
    initial_bias_std: float = 2.0
    """Starting spread of b (w = 0.12 .. 0.88 within one spread of 0)."""
    train_maps: int = 1500
    """Validation maps every candidate is scored on (greedy return; with 300 the gains were map-specific)."""
    selection_maps: int = 1000
    """Other validation maps on which the fitted gate must beat the untrained one (w = 0.5) to be kept."""

    def __post_init__(self) -> None:
        if self.method not in GATE_METHODS:
            raise ValueError(f"method={self.method!r} is unknown: allowed {' or '.join(map(repr, GATE_METHODS))}")
        require_ints(self, ("generations", "population", "elites", "directions", "train_maps", "selection_maps",
                            "rounds", "states", "rollouts"))
        strengths = self.l2 if isinstance(self.l2, (list, tuple)) else None
        if not strengths or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 for v in strengths):
            raise ValueError(f"l2={self.l2!r} must be a non-empty list of positive numbers")
        object.__setattr__(self, "l2", tuple(float(v) for v in strengths))
        check_hidden(self, empty=True)
        if self.hidden and self.method != "counterfactual":
            raise ValueError(f"hidden={list(self.hidden)} needs method='counterfactual': CEM searches the linear "
                             "gate (hidden=[])")
        if self.elites > self.population:
            raise ValueError(f"elites={self.elites} cannot exceed population={self.population}")
        require_numbers(self, ("temperature", "initial_std", "initial_bias_std"), 0, 100, low_open=True)

    def to_dict(self) -> dict:
        return asdict(self)

    def needs(self, world: World, steps: int, features: int) -> list[Need]:
        """The fit's memory: CEM plays every candidate on every map at once; counterfactual training keeps the
        saved disagreement states and their labels' features (`features` floats each), and plays a chunk of
        branched episodes at a time, or its candidate gates (two per L2 strength) on every fitting map at once,
        whichever is more."""
        held = Need("the gate's features", self.train_maps * steps * features * FLOAT, "gate.train_maps")
        if self.method == "cem":
            return [*played_need(world, self.population * self.train_maps, 2, "gate.population x gate.train_maps"),
                    held]
        branched = min(CHUNK, self.states * 2 * self.rollouts)
        candidates = 2 * len(self.l2) * self.train_maps
        labelled = self.rounds * self.states
        played = played_need(world, branched, 2, "gate.states x gate.rollouts") if branched > candidates else \
            played_need(world, candidates, 2, "len(gate.l2) x gate.train_maps")
        return [*played, held,
                Need("the saved disagreement states", labelled * (world.episode_bytes + features * FLOAT),
                     "gate.rounds x gate.states")]


@dataclass
class GateLog:
    """What gate fitting saw: per round, the mean candidate's and the best candidate's return on the training
    maps; on the selection maps, the untrained and fitted gates, and which was kept; the references."""

    mean_return: list[float] = field(default_factory=list)
    best_return: list[float] = field(default_factory=list)
    selection_return: dict[str, float] = field(default_factory=dict)
    kept: str = "untrained"
    references: dict[str, dict] = field(default_factory=dict)
    """Greedy metrics on the selection maps of "rl", "il", "fixed_0.5" and "gate" (the kept one)."""
    seconds: float = 0.0
    method: str = "cem"
    rounds: list[dict] = field(default_factory=list)
    """Counterfactual: per round, the states visited, disagreeing and labelled, the share where RL's action was
    worth more, the L2 strength chosen and the share of the labels' weight the fit decides right."""
    kept_round: str | None = None
    """Counterfactual: which round's gate was kept ("round2"...), if a fitted one was."""
