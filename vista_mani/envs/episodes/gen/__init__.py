"""Episode data set generators (ObjectNav, described objects, R2R) and their verification."""
