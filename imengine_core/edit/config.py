"""Editor settings: every knob of the simulated and gemini editors, loadable from YAML.

The defaults of ``DepictionConfig`` and ``PhotometricConfig`` are the benchmark's
definition of how hard the simulated editor is (a test guards them); a YAML file
given with ``--editor-config`` may change them for experiments. Fault rates are
0 by default; a named difficulty (``DIFFICULTIES``: ``clean``, ``paper``) sets them,
and a file's ``faults`` keys override the difficulty's values one by one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError, model_validator

from ..errors import ImEngineError


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class DepictionConfig(_Strict):
    """How far the depicted goal is from the sampled valid goal.

    Attributes:
        rotation_sigma_deg: std of the rotation angle about a uniformly random axis [deg].
        translation_sigma_m: per-axis std of the translation error [m].
        scale_min: lower bound of the uniform target scale.
        scale_max: upper bound of the uniform target scale.
    """

    rotation_sigma_deg: float = Field(3.0, ge=0.0, le=90.0)
    translation_sigma_m: float = Field(0.005, ge=0.0, le=0.5)
    scale_min: float = Field(0.97, gt=0.0, le=1.0)
    scale_max: float = Field(1.03, ge=1.0, le=10.0)


class PhotometricConfig(_Strict):
    """Photometric corruption (see ``edit/photometric.py``).

    Attributes:
        enabled: apply the corruption at all.
        exposure: gain uniform in ``[1 - exposure, 1 + exposure]``.
        color_cast: per-channel gain uniform in ``[1 - color_cast, 1 + color_cast]``.
        noise_sigma: Gaussian noise std [fraction of 255].
        blur_sigma_max: blur sigma uniform in ``[0, blur_sigma_max]`` [px].
        jpeg_quality: JPEG quality; 0 disables compression.
    """

    enabled: bool = True
    exposure: float = Field(0.2, ge=0.0, le=0.9)
    color_cast: float = Field(0.05, ge=0.0, le=0.5)
    noise_sigma: float = Field(4.0 / 255.0, ge=0.0, le=0.5)
    blur_sigma_max: float = Field(1.0, ge=0.0, le=10.0)
    jpeg_quality: int = Field(85, ge=0, le=100)

    def ranges(self) -> dict:
        """Keyword arguments of ``photometric.sample_params``."""
        return self.model_dump(exclude={"enabled"})


class FaultConfig(_Strict):
    """Fault modes of the simulated goal editor: per-edit probabilities and their ranges.

    Each edit draws every fault independently with its probability (from a stream of
    its own, so an edit no fault hits is the same edit at every difficulty). All
    probabilities are 0 at the ``clean`` difficulty; ``DIFFICULTIES`` names the presets.

    Attributes:
        anchor_altered: probability of moving and turning the anchor in the edited image.
        anchor_shift_m: range of the anchor's horizontal displacement [m].
        anchor_rotation_deg: range of the anchor's rotation about its centre [deg] (random sign; about
            world z, or world x for wall-mounted anchors).
        image_shift: probability of translating the whole edited image.
        image_shift_px: range of the shift length [px] (random direction).
        infeasible_goal: probability of depicting a goal that penetrates the anchor, floats or
            cannot stay where it is drawn.
        infeasible_kind: ``penetrate``, ``float``, ``unstable`` or ``any`` (drawn per edit).
        penetration_m: range of the depth [m] the depicted target sinks into the anchor.
        float_m: range of the height [m] the depicted target floats above its goal.
        unstable_tilt_deg: range of the tilt [deg] of an ``unstable`` goal about a horizontal
            axis through the target's centre (then raised clear of the anchor).
        wrong_relation: probability of drawing the target plausibly but not in the relation:
            resting upright on the table beside the anchor.
        wrong_relation_gap_m: range of the gap [m] between the target's and the anchor's
            footprints on the table.
    """

    anchor_altered: float = Field(0.0, ge=0.0, le=1.0)
    anchor_shift_m: tuple[float, float] = (0.03, 0.05)
    anchor_rotation_deg: tuple[float, float] = (0.0, 10.0)
    image_shift: float = Field(0.0, ge=0.0, le=1.0)
    image_shift_px: tuple[float, float] = (8.0, 24.0)
    infeasible_goal: float = Field(0.0, ge=0.0, le=1.0)
    infeasible_kind: Literal["penetrate", "float", "unstable", "any"] = "any"
    penetration_m: tuple[float, float] = (0.01, 0.03)
    float_m: tuple[float, float] = (0.03, 0.06)
    unstable_tilt_deg: tuple[float, float] = (25.0, 50.0)
    wrong_relation: float = Field(0.0, ge=0.0, le=1.0)
    wrong_relation_gap_m: tuple[float, float] = (0.03, 0.10)

    @model_validator(mode="after")
    def _ranges(self) -> "FaultConfig":
        for name in ("anchor_shift_m", "anchor_rotation_deg", "image_shift_px", "penetration_m", "float_m",
                     "unstable_tilt_deg", "wrong_relation_gap_m"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi:
                raise ValueError(f"{name}: expected 0 <= low <= high, got [{lo}, {hi}]")
        return self

    def rates(self) -> dict[str, float]:
        """``{fault: probability per edit}`` in the order the editor draws them."""
        return {k: getattr(self, k) for k in FAULTS}

    def faulty_fraction(self) -> float:
        """Probability that an edit has at least one fault."""
        return float(1.0 - np.prod([1.0 - p for p in self.rates().values()]))


# The fault modes, in the order an edit draws them.
FAULTS = ("anchor_altered", "wrong_relation", "infeasible_goal", "image_shift")

# Named difficulties of the simulated editor. ``paper``: about one edit in ten is faulty
# (PAPER.tex, goal generation: 35/40 successes, most of the five failures from the edit:
# infeasible goal states and altered anchors); ``clean``: no faults, for ablations.
DIFFICULTIES: dict[str, dict[str, float]] = {
    "clean": {},
    "paper": {"anchor_altered": 0.03, "wrong_relation": 0.03, "infeasible_goal": 0.03, "image_shift": 0.01},
}
Difficulty = Literal["clean", "paper"]


class GeminiConfig(_Strict):
    """The gemini editor. Unset fields fall back to the environment.

    Attributes:
        model: model id (else ``$IMENGINE_GEMINI_MODEL``, else ``DEFAULT_GEMINI_MODEL``).
        api_key: API key (else ``$GEMINI_API_KEY``, else ``$GOOGLE_API_KEY``).
        base_url: API endpoint (else ``$IMENGINE_GEMINI_BASE_URL``, else Google's).
        timeout_s: per-request timeout [s].
        attempts: attempts per edit, the first included (retries on 408/429/5xx).
        initial_delay_s: first backoff delay [s]; doubles per retry.
        max_delay_s: backoff cap [s].
        jitter: random extra delay fraction of the backoff.
        on_size_mismatch: ``resize`` the returned image to the render's size, or ``reject`` it.
    """

    model: str | None = None
    api_key: SecretStr | None = None
    base_url: str | None = None
    timeout_s: float = Field(120.0, gt=0.0)
    attempts: int = Field(5, ge=1, le=20)
    initial_delay_s: float = Field(1.0, ge=0.0)
    max_delay_s: float = Field(60.0, ge=0.0)
    jitter: float = Field(0.5, ge=0.0)
    on_size_mismatch: Literal["resize", "reject"] = "resize"


class EditorConfig(_Strict):
    """All editor settings.

    Attributes:
        backend: ``simulated`` (offline default) or ``gemini``.
        depiction: simulated editor's depiction error.
        photometric: simulated editor's photometric corruption.
        faults: simulated editor's fault modes.
        gemini: gemini editor settings.
    """

    backend: Literal["simulated", "gemini"] = "simulated"
    depiction: DepictionConfig = Field(default_factory=DepictionConfig)
    photometric: PhotometricConfig = Field(default_factory=PhotometricConfig)
    faults: FaultConfig = Field(default_factory=FaultConfig)
    gemini: GeminiConfig = Field(default_factory=GeminiConfig)

    def to_yaml_dict(self) -> dict:
        """Plain data that ``parse_editor_config`` reads back (the API key is never written)."""
        d = self.model_dump(mode="json")
        d["gemini"].pop("api_key", None)
        return d


class EditorConfigError(ImEngineError, ValueError):
    """An editor config is invalid; the message names the key."""

    def __init__(self, message: str, key: str | None = None):
        self.key = key
        super().__init__(f"editor config key '{key}': {message}" if key else message)


def parse_editor_config(raw: dict | None) -> EditorConfig:
    """Validates editor settings given as Python data; unknown keys are an error naming the key."""
    if raw is None:
        return EditorConfig()
    if not isinstance(raw, dict):
        raise EditorConfigError(f"an editor config is a mapping, got {type(raw).__name__}")
    try:
        return EditorConfig(**raw)
    except ValidationError as e:
        err = e.errors()[0]
        key = ".".join(str(x) for x in err["loc"])
        msg = "unknown key" if err["type"] == "extra_forbidden" else err["msg"].removeprefix("Value error, ")
        head, sep, rest = msg.partition(": ")
        if sep and head.isidentifier():  # model-level check: "field: message"
            key, msg = f"{key}.{head}" if key else head, rest
        raise EditorConfigError(msg, key=key or None) from None


def load_editor_config(path: str | Path | None) -> EditorConfig:
    """Reads an editor config YAML file (``None``: the defaults)."""
    if path is None:
        return EditorConfig()
    path = Path(path)
    if not path.exists():
        raise EditorConfigError(f"editor config file not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise EditorConfigError(f"{path}: not valid YAML: {e}") from None
    return parse_editor_config(raw or {})


def dump_editor_config(config: EditorConfig, path: str | Path) -> Path:
    """Writes ``config`` as YAML (without the API key)."""
    from ..atomic import atomic_write_text

    return atomic_write_text(path, yaml.safe_dump(config.to_yaml_dict(), sort_keys=False))


def with_difficulty(raw: dict | None, difficulty: str | None) -> dict | None:
    """Editor settings as plain data with the fault rates of ``difficulty``.

    The file's own ``faults`` keys (``raw``) win over the difficulty's, key by key; ``None``
    keeps the file's (or the default, clean) rates. The result is what stages receive,
    so that it enters their cache keys (``None`` stays ``None`` at the clean difficulty).

    Raises:
        EditorConfigError: unknown difficulty, or invalid settings (naming the key).
    """
    if difficulty is not None and difficulty not in DIFFICULTIES:
        raise EditorConfigError(f"unknown difficulty '{difficulty}'; known: {', '.join(DIFFICULTIES)}",
                                key="difficulty")
    out = dict(raw or {})
    faults = out.get("faults") or {}
    if not isinstance(faults, dict):
        raise EditorConfigError("expected a mapping", key="faults")
    merged = {**DIFFICULTIES.get(difficulty or "", {}), **faults}
    if merged:
        out["faults"] = merged
    parse_editor_config(out)  # raises naming the bad key
    return out if out or raw is not None else None
