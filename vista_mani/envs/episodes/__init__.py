"""Episodes: the on-disk schema and its validation, language (descriptions, instructions, routes), generators."""
