"""The networks, one file per model family, each registering its builders with
``@register_model("name")`` (:mod:`handkit.models._registry`); ``create_model(name, **kwargs)``
builds one. Importing this package imports every model file, so all of them are registered."""

from handkit.models import centernet, duhandlocnet, handclasnet, handdetnet, pose3dnet  # noqa: F401  (registers them)
from handkit.models._registry import create_model, list_models, register_model

__all__ = ["create_model", "list_models", "register_model"]
