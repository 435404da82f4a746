"""``imengine render``: lay out one manifest scene and render its first view to a folder."""

from __future__ import annotations

from pathlib import Path

import typer

from .common import user_errors


def render_manifest_scene(manifest: Path, scene_id: str, out: Path, width: int, height: int) -> dict[str, Path]:
    """Loads the scene, lays it out, renders the default view and writes s0/depth0/seg0/camera."""
    from imengine_core.dataset.scene_files import save_rendered_scene
    from imengine_core.manifest.scene_manifest import load_manifest
    from imengine_core.sim.layout import scene_layout
    from imengine_core.sim.render import SceneRenderer
    from imengine_core.sim.scene import build_spec, compile_scene
    from imengine_core.sim.view import ViewSettings, objects_aabb, select_view

    scene = load_manifest(manifest).scene(scene_id)
    settings = ViewSettings(width=width, height=height)
    layout = scene_layout(scene)
    sim = compile_scene(layout, build_spec(layout, offscreen=(max(width, 1200), max(height, 896))))
    camera = select_view(objects_aabb(layout), settings)
    with SceneRenderer(sim) as renderer:
        rendered = renderer.render(camera)
    return save_rendered_scene(rendered, out)


def register(app: typer.Typer) -> None:
    @app.command("render")
    def render(
        manifest: Path = typer.Option(..., "--manifest", help="Scene manifest (YAML)."),
        scene: str = typer.Option(..., "--scene", help="Scene id in the manifest."),
        out: Path = typer.Option(..., "--out", help="Folder for s0.png, depth0.npy, seg0.png, camera.json."),
        width: int = typer.Option(1200, "--width", min=16, help="Image width [px]."),
        height: int = typer.Option(896, "--height", min=16, help="Image height [px]."),
    ) -> None:
        """Render a scene's first view (RGB, depth, segmentation, camera)."""
        with user_errors():
            paths = render_manifest_scene(manifest, scene, out, width, height)
        for p in paths.values():
            typer.echo(str(p))
