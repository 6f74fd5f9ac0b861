"""G2P learner: motor babbling, per-leg inverse maps, refinement; MCAP recorder, replay and report."""
