"""Scenes: the typed scene spec, splits and styles, the asset builders and the procedural generator."""
