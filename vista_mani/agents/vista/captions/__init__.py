"""Captioners for VISTA's imagination: template captions with train priors, a local Qwen2-VL."""
