"""The truth: vehicle dynamics, roads, the world (states, physics, collisions) and HDV drivers."""
