"""What acts in the simulator (installed as ``takead.actors``): the privileged expert, the shadow expert
and takeover monitor, rollout and demonstration workers, recording, renders, every policy by name
(ARCHITECTURE.md)."""
