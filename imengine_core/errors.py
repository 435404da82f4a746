"""Exception hierarchy shared by the core packages."""

from __future__ import annotations


class ImEngineError(Exception):
    """Base class of every error raised by ``imengine_core``."""


class ManifestError(ImEngineError, ValueError):
    """A scene manifest is invalid.

    Attributes:
        scene: the scene id the problem belongs to (``None`` for file-level problems).
        field: dotted path of the offending field (``target.params.radius``).
    """

    def __init__(self, message: str, scene: str | None = None, field: str | None = None):
        self.scene = scene
        self.field = field
        where = []
        if scene is not None:
            where.append(f"scene '{scene}'")
        if field:
            where.append(f"field '{field}'")
        prefix = (", ".join(where) + ": ") if where else ""
        super().__init__(prefix + message)


class AssetError(ImEngineError, ValueError):
    """An asset cannot be generated or loaded (bad params, bad mesh file)."""


class SimulationError(ImEngineError, RuntimeError):
    """MuJoCo scene assembly or rendering failed."""


class EditRejected(ImEngineError):
    """The pipeline refuses what an edit depicts (anchor changed, no physically valid goal, the
    relation does not hold): asking the editor again, with a new seed, may succeed."""
