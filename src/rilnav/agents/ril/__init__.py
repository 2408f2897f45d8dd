"""RIL (paper Alg. 4) end to end, and the learners that work over a RIL run's parts (the Q-threshold)."""
