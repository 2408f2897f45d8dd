"""Learning modules: the networks, DQN (RL), behaviour cloning (IL), tabular Q-learning, checkpoints."""
