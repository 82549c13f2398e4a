"""The multi-agent environment: observation, noise, reward and the ParallelEnv itself."""
