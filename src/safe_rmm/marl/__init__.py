"""Robust MAPPO (paper Sec. IV-A, Alg. 1). Knows nothing about driving: it sees observation
arrays, action masks, a global state and the PettingZoo ParallelEnv API."""
