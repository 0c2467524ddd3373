"""The run system: the round loop, the run directory, the services it asks for collection and
learning (in this process, or as the Ray roles of :mod:`takead.run.roles`), the collection's
status, the pool control, W&B tracking and the chaos run (ARCHITECTURE.md)."""
