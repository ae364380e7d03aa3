"""Language of the episodes: Pasture-style descriptions, R2R-style instructions and the routes they describe."""
