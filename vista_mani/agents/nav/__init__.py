"""The mapping, exploration and planning stack of the frontier agents (CoW, ESC-style commonsense)."""
