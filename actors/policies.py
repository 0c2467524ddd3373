"""Registers the policies that live with the actors (the privileged expert) with ``takead``."""

from actors.expert import BinnedExpertPolicy, ExpertPolicy
from takead.policies import register_policy

register_policy("expert", ExpertPolicy)
register_policy("expert-binned", BinnedExpertPolicy)
