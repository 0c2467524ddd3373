"""The run's own config: rounds, samples, actors, evaluation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from takead.config.fields import AtLeastOne, Count
from takead.validation import OneOf, Range, validate


@dataclass(frozen=True)
class RunConfig:
    """The round loop of ``takead run``."""

    rounds: AtLeastOne = 4
    """Post-optimisation rounds (the paper's gains saturate after 4)."""
    samples: AtLeastOne = 2000
    """Takeover samples to store per round."""
    actors: AtLeastOne = 2
    """Rollout actors."""
    eval_routes: Count = 0
    """Routes of ``eval_split`` evaluated after every round (0 = the whole split)."""
    eval_workers: AtLeastOne = 2
    eval_split: Annotated[str, OneOf("val", "test")] = "val"
    """The split every round is evaluated on, and the run's round chosen by (best DS): ``val``; ``test``
    evaluates every round on the test split (how the v1 results were made; no choice then)."""
    test_chosen: bool = True
    """After the last round, evaluate the round chosen on ``eval_split`` once on the test split
    (its ``eval.json``; ``chosen.json`` says which round and why)."""
    collect_below: Annotated[float, Range(ge=0, le=100, why="must be in [0, 100] (DS)")] = 0.0
    """Collect each round only on the scenario types whose DS in the previous round's evaluation is
    below this (the paper: 60); 0 = on every type."""
    wandb_project: str = ""
    """Also log every round's closed-loop and collection scalars (those of ``RUN/tensorboard/rounds``)
    to this Weights & Biases project (needs ``pip install 'takead[wandb]'``; ``WANDB_MODE=offline``
    records locally); empty = TensorBoard only."""

    def __post_init__(self) -> None:
        validate(self)
