"""What every learner builds on: networks from a world's spaces, trained policies, run directories, learning
checks, memory needs, the blocks of validation maps, and the registry's entry type."""
