"""The navigation environments, one ManiSkill env per file (ObjectNav, described objects, R2R routes)."""
