"""The learners, by family (docs/architecture.md, "The learners' house"): `base` (networks, policies, run
directories, learning checks, memory needs, validation-map blocks, the registry's entry type), `dqn` (DQN and the
learners built on its training loop), `bc` (behaviour cloning and DAgger), `integration` (RIL's mixture, its
fits, branching, arbitration), `ril` (RIL and the learners over its parts), `tabular` (Q-learning); on top, the
registry that collects every algorithm's entry and `rilnav.train`."""
