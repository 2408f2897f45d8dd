"""The integration of an RL and an IL policy: the paper's gated mixture, its fits (counterfactual, CEM), the
branched rollouts they score decisions with, and arbitration by RL's Q-advantage."""
