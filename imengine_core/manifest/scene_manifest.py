"""Scene manifests: the YAML list of scenes a build runs over.

Each scene is ``{id, task: goal|grasp, description, target: {asset, params},
anchor: {asset, params} (goal only), relation (goal only) | grasp_category
(grasp only), seed, split (optional)}``. ``load_manifest`` validates everything
it can without building meshes: keys, asset kinds, generator params and their
ranges, relations against the asset kinds they accept, duplicate ids, and the
files of ``mesh`` assets. Every error names the scene id and the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import AssetError, ManifestError

GRASP_CATEGORIES = ("paper_cup", "power_drill", "spray_bottle", "trigger_sprayer", "wine_glass")


class AssetRef(BaseModel):
    """A generated asset: a registered kind and its params."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    asset: str
    params: dict = Field(default_factory=dict)


class Scene(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    id: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
    task: Literal["goal", "grasp"]
    description: str = ""
    target: AssetRef
    anchor: AssetRef | None = None
    relation: str | None = None
    grasp_category: str | None = None
    split: Literal["train", "test"] | None = None
    seed: int = Field(0, ge=0)

    @model_validator(mode="after")
    def _task_fields(self) -> "Scene":
        if self.task == "goal":
            if self.anchor is None:
                raise ValueError("anchor: a goal scene needs an anchor")
            if self.relation is None:
                raise ValueError("relation: a goal scene needs a relation")
            if self.grasp_category is not None:
                raise ValueError("grasp_category: only grasp scenes have a grasp category")
        else:
            if self.grasp_category is None:
                raise ValueError("grasp_category: a grasp scene needs a grasp category")
            if self.anchor is not None or self.relation is not None:
                raise ValueError("anchor: grasp scenes have no separate anchor (the object is the anchor)")
        return self


class Manifest(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = ""
    scenes: list[Scene]
    path: str | None = None  # where it was loaded from (mesh paths are relative to it)

    def scene(self, scene_id: str) -> Scene:
        for s in self.scenes:
            if s.id == scene_id:
                return s
        ids = [s.id for s in self.scenes]
        shown = ", ".join(ids[:12]) + (" …" if len(ids) > 12 else "")
        raise ManifestError(f"no scene '{scene_id}' in the manifest; scenes: {shown}")

    def subset(self, ids: list[str]) -> "Manifest":
        keep = set(ids)
        return self.model_copy(update={"scenes": [s for s in self.scenes if s.id in keep]})


def load_manifest(path: str | Path) -> Manifest:
    """Reads and validates a manifest file; raises ``ManifestError`` naming scene and field."""
    path = Path(path)
    if not path.exists():
        raise ManifestError(f"manifest file not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ManifestError(f"{path}: not valid YAML: {e}") from None
    return parse_manifest(raw, base_dir=path.parent, path=str(path))


def parse_manifest(raw, base_dir: str | Path = ".", path: str | None = None) -> Manifest:
    """Validates a manifest given as Python data (a list of scenes or ``{scenes: [...]}``)."""
    if isinstance(raw, list):
        raw = {"scenes": raw}
    if not isinstance(raw, dict) or not isinstance(raw.get("scenes"), list):
        raise ManifestError("a manifest is a list of scenes (or a mapping with a 'scenes' list)")
    scenes_raw = raw["scenes"]
    scenes: list[Scene] = []
    seen: set[str] = set()
    for i, s in enumerate(scenes_raw):
        sid = s.get("id") if isinstance(s, dict) else None
        label = str(sid) if sid is not None else f"#{i}"
        if not isinstance(s, dict):
            raise ManifestError("a scene must be a mapping", scene=label)
        s = _resolve_mesh_paths(s, Path(base_dir))
        try:
            scene = Scene(**s)
        except ValidationError as e:
            err = e.errors()[0]
            loc = ".".join(str(x) for x in err["loc"])
            msg = err["msg"].removeprefix("Value error, ")
            if not loc and ":" in msg:  # model-level check: "field: message"
                loc, msg = msg.split(":", 1)
            raise ManifestError(msg.strip(), scene=label, field=loc or None) from None
        if scene.id in seen:
            raise ManifestError("duplicate scene id", scene=scene.id, field="id")
        seen.add(scene.id)
        _check_assets(scene)
        scenes.append(scene)
    top = {k: v for k, v in raw.items() if k != "scenes"}
    unknown = set(top) - {"name"}
    if unknown:
        raise ManifestError(f"unknown top-level keys {sorted(unknown)}; allowed: name, scenes")
    return Manifest(name=str(top.get("name", "")), scenes=scenes, path=path)


def _resolve_mesh_paths(s: dict, base: Path) -> dict:
    """Makes ``mesh`` asset paths absolute (they are written relative to the manifest)."""
    out = dict(s)
    for role in ("target", "anchor"):
        ref = out.get(role)
        if isinstance(ref, dict) and ref.get("asset") == "mesh" and isinstance(ref.get("params"), dict):
            params = dict(ref["params"])
            for key in ("path", "annotations"):
                if isinstance(params.get(key), str) and not Path(params[key]).is_absolute():
                    params[key] = str((base / params[key]).resolve())
            out[role] = {**ref, "params": params}
    return out


def _check_assets(scene: Scene) -> None:
    from ..assets.registry import validate_params

    for role in ("target", "anchor"):
        ref: AssetRef | None = getattr(scene, role)
        if ref is None:
            continue
        try:
            validate_params(ref.asset, ref.params)
        except AssetError as e:
            msg = str(e)
            field = f"{role}.asset" if msg.startswith("unknown asset") else f"{role}.params"
            if "bad params" in msg:
                name = msg.split(": ", 2)[1] if msg.count(": ") >= 2 else ""
                field = f"{role}.params.{name}" if name else field
            raise ManifestError(msg, scene=scene.id, field=field) from None
    if scene.task == "goal":
        from ..assets.relations import relations

        rels = relations()
        if scene.relation not in rels:
            raise ManifestError(
                f"unknown relation '{scene.relation}'; known relations: {', '.join(sorted(rels))}",
                scene=scene.id, field="relation",
            )
        rel = rels[scene.relation]
        if scene.target.asset not in rel.target_kinds and scene.target.asset != "mesh":
            raise ManifestError(
                f"relation '{rel.name}' takes a target of kind {list(rel.target_kinds)}, got '{scene.target.asset}'",
                scene=scene.id, field="target.asset",
            )
        assert scene.anchor is not None  # ``Scene._task_fields``: a goal scene has an anchor
        if scene.anchor.asset not in rel.anchor_kinds and scene.anchor.asset != "mesh":
            raise ManifestError(
                f"relation '{rel.name}' takes an anchor of kind {list(rel.anchor_kinds)}, got '{scene.anchor.asset}'",
                scene=scene.id, field="anchor.asset",
            )
    elif scene.grasp_category not in GRASP_CATEGORIES:
        raise ManifestError(
            f"unknown grasp category '{scene.grasp_category}'; known: {', '.join(GRASP_CATEGORIES)}",
            scene=scene.id, field="grasp_category",
        )
