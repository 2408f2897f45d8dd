"""Tabular Q-learning on fixed maps: the paper's Alg. 1 literally, a reference for the deep RL module."""
