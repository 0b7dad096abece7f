"""The simulated world: paths, motion models, planar poses, the scenario generator."""
