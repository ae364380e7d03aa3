"""The procedural apartment generator (rooms, doors, furniture, targets), deterministic per scene id."""
