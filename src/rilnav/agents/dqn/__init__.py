"""The DQN family: DQN (the paper's RL module) and its replay, and the learners built on its training loop
(DQfD, SQIL, JSRL); training checkpoints of any of them."""
