"""High-level policies that need no training."""
