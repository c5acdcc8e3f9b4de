"""Layer 4, experiments: many episodes, statistics and figures."""
