"""Layer 5, learning: Monte-Carlo RL of landmark-selection policies with a k-NN Q-function."""
