"""Grasp-synthesis objects with functional-region annotations.

Every module here registers its asset kinds on import.
"""

from ..._autoload import import_submodules

import_submodules(__name__, __path__)
