"""Relation predicates of the goal tasks, one module per relation (registered on import)."""

from ..._autoload import import_submodules

import_submodules(__name__, __path__)
