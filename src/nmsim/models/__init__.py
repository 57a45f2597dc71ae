"""Models as data: the TOML schema, the loader and the built-in model files."""

from nmsim.models.model import Model
from nmsim.models.loader import BUILTIN_MODELS, builtin_text, load_model

__all__ = ["BUILTIN_MODELS", "Model", "builtin_text", "load_model"]
