"""TakeAD on highway-env: preference-based post-optimisation of an end-to-end driving policy
from expert takeover data, as a distributed actor-learner system on Ray."""

__version__ = "0.1.0"

from takead.envs import register_envs  # noqa: E402  (gymnasium ids on import, as highway-env does)

register_envs()
