"""VISTA's navigational chain of thought: the reasoner interface and its rules, hf and openai backends."""
