"""Backend construction: the one place that picks a real model or its offline stand-in.

Imports run one way: the contracts (``edit/protocol.py``, ``perception/depth.py``) ← the
backends (``edit/gemini.py``, ``perception/depth.DepthAnythingDepth``, ``imengine_core/simulated``)
← this factory. Stages and benchmarks build their editors and depth estimators here, so no
contract module has to import the backends that implement it.
"""

from __future__ import annotations

from pathlib import Path

from .edit.config import EditorConfig
from .edit.protocol import EditError, Editor
from .errors import ImEngineError
from .perception.depth import DepthAnythingDepth, DepthConfig, DepthEstimator
from .perception.hand import HandEstimator
from .simulated.depth import SimulatedDepth


def make_editor(config: EditorConfig | None = None, *, layout=None, relation: str | None = None,
                record_dir: str | Path | None = None, fault_key: int | None = None) -> Editor:
    """The goal editor backend ``config.backend`` names.

    Args:
        config: an ``EditorConfig`` (default: the benchmark defaults, ``simulated``).
        layout: the scene's ``SceneLayout`` (simulated backend only).
        relation: the scene's goal relation (simulated backend only).
        record_dir: folder of the sealed evaluation record and sidecar (simulated backend only).
        fault_key: the scene's key for the simulated editor's fault draws (``simulated.goal_editor.scene_key``).

    Raises:
        EditError: the simulated backend lacks its scene arguments.
    """
    config = config or EditorConfig()
    if config.backend == "gemini":
        from .edit.gemini import GeminiEditor

        return GeminiEditor(config.gemini)
    missing = [n for n, v in (("layout", layout), ("relation", relation), ("record_dir", record_dir)) if v is None]
    if missing:
        raise EditError(f"the simulated editor needs {', '.join(missing)}")
    assert relation is not None and record_dir is not None  # ``missing`` is empty
    from .simulated.goal_editor import SimulatedGoalEditor

    return SimulatedGoalEditor(layout, relation, record_dir, config, fault_key=fault_key)


def make_grasp_editor(config: EditorConfig | None = None, *, layout, category: str, record_dir: str | Path,
                      starts: int | None = None) -> Editor:
    """The grasp editor backend ``config.backend`` names (only ``simulated`` draws grasps).

    Args:
        config: an ``EditorConfig`` (default: the benchmark defaults); the simulated grasp
            editor takes its photometric settings.
        layout: the grasp scene's ``SceneLayout`` (one free object named ``object``).
        category: the grasp category (``simulated.grasp_fit.GRASP_SPECS``).
        record_dir: folder of the sealed grasp record and sidecar.
        starts: most starts of the grasp fit (default: the category's).

    Raises:
        ImEngineError: ``config.backend`` is not ``simulated``.
    """
    config = config or EditorConfig()
    if config.backend != "simulated":
        raise ImEngineError(f"editor: grasp scenes support the 'simulated' backend only, got '{config.backend}'")
    from .simulated.grasp_editor import SimulatedGraspEditor

    return SimulatedGraspEditor(layout, category, record_dir, config, starts=starts)


def make_depth_estimator(config: DepthConfig | None = None, *,
                         record_dir: str | Path | None = None) -> DepthEstimator:
    """The monocular depth backend ``config.backend`` names.

    Args:
        config: a ``DepthConfig`` (default: the benchmark's simulated depth).
        record_dir: the sealed folder holding the simulated editor's sidecar, which the
            simulated depth reads when ``estimate`` is given none (ignored by real models).
    """
    config = config or DepthConfig()
    if config.backend == "simulated":
        return SimulatedDepth(config, record_dir=record_dir)
    if config.backend == "depth_anything":
        return DepthAnythingDepth(config)
    raise ImEngineError(f"unknown depth backend '{config.backend}'")


def make_hand_estimator(record_dir: str | Path) -> HandEstimator:
    """The hand estimator of grasp perception: HaMeR's offline stand-in, which reads the sealed grasp
    record in ``record_dir`` as its network output (``perception.hand.HamerHandEstimator`` loads the
    real model from a local path and is built by its callers)."""
    from .simulated.hand import SimulatedHandEstimator

    return SimulatedHandEstimator(record_dir)
