"""Goal-generation assets (targets and anchors) and their goal relations.

Every module here registers its asset kinds and relations on import.
"""

from ..._autoload import import_submodules

import_submodules(__name__, __path__)
