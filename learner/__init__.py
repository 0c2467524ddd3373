"""What stores, learns and drives rounds: the replay store, the DAgger/SimPO learner, the Ray roles,
the pool control, one collection round, the round loop (ARCHITECTURE.md)."""
