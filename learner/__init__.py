"""Learning (installed as ``takead.learner``): the DAgger/SimPO learner, one round's learner as every
round sets it up, pre-training, the replay store it reads, and learning offline from a stored
collection (ARCHITECTURE.md)."""
