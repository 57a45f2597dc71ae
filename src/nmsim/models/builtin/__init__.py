"""Built-in model files (TOML), listed by nmsim.models.BUILTIN_MODELS."""
