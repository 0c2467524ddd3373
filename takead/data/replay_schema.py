"""The schema of every sample the system records, built from a perception config and the policy's
sizes: a demonstration's fields, and a rollout's (the demonstration's plus the policy's own
distributions, choices, plan and control). The actors record with it; the replay store and every
reader check against it (:meth:`takead.policy.checkpoint.Checkpoint.replay_schema`)."""

from __future__ import annotations

from takead.config import ObservationConfig
from takead.control import N_BRAKE, N_STEER, N_THROTTLE, PLAN_POINTS
from takead.data.schema import SampleSchema, sample_schema
from takead.perception import observation_space


def demo_schema(cfg: ObservationConfig | None = None, policy_fields: dict | None = None) -> SampleSchema:
    """A demonstration's samples (with ``policy_fields`` added: a rollout's)."""
    space = observation_space(cfg or ObservationConfig())
    shapes = {k: space[k].shape for k in ("agents", "lanes", "lane_attrs", "ego", "command")}
    return sample_schema(shapes, traj_points=PLAN_POINTS, n_agents=shapes["agents"][0], policy_fields=policy_fields)


def policy_fields(vocab_size: int, plan_points: int = 6) -> dict[str, tuple]:
    """The ``policy/*`` fields of a rollout sample: distributions, choices, plan and control."""
    return {"traj_probs": (vocab_size,), "throttle_probs": (N_THROTTLE,), "brake_probs": (N_BRAKE,), "steer_probs": (N_STEER,),
            "traj_index": (1,), "bins": (3,), "plan": (plan_points, 2), "control": (3,)}


def replay_schema(observation: ObservationConfig, vocab_size: int, plan_points: int) -> SampleSchema:
    """Every sample a rollout records (takeover segments, pre-trigger states and policy samples
    alike): the demonstrations' fields and the policy's (:func:`policy_fields`)."""
    return demo_schema(observation, policy_fields(vocab_size, plan_points))
