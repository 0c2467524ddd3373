"""The end-to-end driving policy: trajectory vocabulary, control from trajectories, ensemble."""
