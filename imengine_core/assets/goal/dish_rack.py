"""Dish racks: two designs with parallel rails between which a plate's rim is wedged upright.

Both share one object frame: z up, the origin is the bottom centre, rails run
along y and follow each other along x (the slot normal). Rail ``k`` is a set of
capsules annotated as regions ``rail{k}_{j}`` (a segment with a radius), slot
``k`` lies between rails ``k`` and ``k + 1``.

* ``dish_rack_1``: a wooden board with rows of round pegs (two pegs per row).
* ``dish_rack_2``: a coated-wire drainer: a tray with inverted-U wire arches.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..asset import Annotations, AssetDesign, CollisionPart, Region, VisualPart
from ..primitives import box, capsule_between, concatenate, noise_texture, with_box_uv
from ..registry import AssetParams, register


def _segment_region(p0: np.ndarray, p1: np.ndarray, radius: float) -> Region:
    """A capsule from ``p0`` to ``p1`` as a Region (segment along the local z axis)."""
    d = p1 - p0
    L = float(np.linalg.norm(d))
    z = d / L
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return Region(center=(p0 + p1) / 2, half_extents=np.array([0.0, 0.0, L / 2]),
                  R=np.stack([x, np.cross(z, x), z], axis=1), radius=radius)


def _rack_annotations(xs: np.ndarray, floor: float, rail_r: float, rail_h: float, half_span: float,
                      rails: list[list[tuple[np.ndarray, np.ndarray]]]) -> Annotations:
    ann = Annotations(
        axes={"slot_normal": np.array([1.0, 0.0, 0.0]), "rail_axis": np.array([0.0, 1.0, 0.0])},
        scalars={"n_rails": float(len(xs)), "n_slots": float(len(xs) - 1), "floor_z": floor,
                 "rail_radius": rail_r, "rail_height": rail_h, "rail_half_span": half_span,
                 "rail_gap": float(xs[1] - xs[0] - 2 * rail_r)},
    )
    for k, segs in enumerate(rails):
        ann.points[f"rail{k}"] = np.array([xs[k], 0.0, floor])
        for j, (a, b) in enumerate(segs):
            ann.regions[f"rail{k}_{j}"] = _segment_region(a, b, rail_r)
    for k in range(len(xs) - 1):
        ann.points[f"slot{k}_center"] = np.array([(xs[k] + xs[k + 1]) / 2, 0.0, floor])
    return ann


class DishRack1Params(AssetParams):
    n_rows: int = Field(5, ge=4, le=7, description="rows of pegs")
    pitch: float = Field(0.055, ge=0.050, le=0.065, description="row spacing [m]")
    peg_radius: float = Field(0.005, ge=0.004, le=0.006, description="peg radius [m]")
    peg_height: float = Field(0.07, ge=0.06, le=0.09, description="peg height above the board [m]")
    peg_spread: float = Field(0.05, ge=0.04, le=0.06, description="peg distance from the rack's mid-line [m]")
    board_thickness: float = Field(0.015, ge=0.012, le=0.02, description="board thickness [m]")
    board_width: float = Field(0.16, ge=0.15, le=0.20, description="board size along the rows [m]")
    mass: float = Field(0.9, ge=0.6, le=1.5, description="mass [kg]")
    grain_seed: int = Field(11, ge=0, le=99, description="seed of the wood texture")


@register("dish_rack_1", DishRack1Params, role="goal_anchor")
def make_dish_rack_1(p: DishRack1Params) -> AssetDesign:
    """A wooden peg board: rows of dowels, a plate stands between two rows."""
    xs = (np.arange(p.n_rows) - (p.n_rows - 1) / 2) * p.pitch
    t = p.board_thickness
    board = box((xs[-1] - xs[0] + 2 * p.pitch, p.board_width, t), center=(0, 0, t / 2))
    rails, pegs = [], []
    for x in xs:
        segs = []
        for y in (-p.peg_spread, p.peg_spread):
            a, b = np.array([x, y, t - 0.004]), np.array([x, y, t + p.peg_height - p.peg_radius])
            segs.append((a, b))
            pegs.append(capsule_between(a, b, p.peg_radius))
        rails.append(segs)
    wood = noise_texture((0.70, 0.55, 0.36), amplitude=0.18, seed=p.grain_seed)
    visual = [VisualPart(with_box_uv(board, scale=4.0), texture=wood),
              VisualPart(concatenate(pegs), rgba=(0.62, 0.46, 0.30, 1.0))]
    return AssetDesign(
        visual=visual,
        collision=[CollisionPart(m, convex=True) for m in [board, *pegs]],
        mass=p.mass,
        annotations=_rack_annotations(xs, t, p.peg_radius, p.peg_height, p.peg_spread, rails),
        rest_rotation=np.eye(3),
    )


class DishRack2Params(AssetParams):
    n_arches: int = Field(5, ge=4, le=7, description="number of wire arches")
    pitch: float = Field(0.058, ge=0.052, le=0.066, description="arch spacing [m]")
    wire_radius: float = Field(0.004, ge=0.003, le=0.005, description="wire radius [m]")
    arch_height: float = Field(0.08, ge=0.065, le=0.10, description="arch top above the tray floor [m]")
    arch_half_width: float = Field(0.06, ge=0.05, le=0.07, description="arch half width along y [m]")
    tray_width: float = Field(0.20, ge=0.18, le=0.24, description="tray size along y [m]")
    tray_floor: float = Field(0.008, ge=0.006, le=0.012, description="tray floor thickness [m]")
    tray_wall: float = Field(0.025, ge=0.02, le=0.035, description="tray side-wall height [m]")
    mass: float = Field(0.7, ge=0.4, le=1.2, description="mass [kg]")


@register("dish_rack_2", DishRack2Params, role="goal_anchor")
def make_dish_rack_2(p: DishRack2Params) -> AssetDesign:
    """A white coated-wire drainer on a grey tray; a plate leans on the next arch."""
    xs = (np.arange(p.n_arches) - (p.n_arches - 1) / 2) * p.pitch
    f, wt = p.tray_floor, 0.006
    lx = xs[-1] - xs[0] + 2 * p.pitch
    tray = [box((lx, p.tray_width, f), center=(0, 0, f / 2))]
    for s in (-1, 1):  # low side walls all round
        tray.append(box((lx, wt, p.tray_wall), center=(0, s * (p.tray_width - wt) / 2, p.tray_wall / 2)))
        tray.append(box((wt, p.tray_width - 2 * wt, p.tray_wall), center=(s * (lx - wt) / 2, 0, p.tray_wall / 2)))
    rails, wires = [], []
    H, w, r = f + p.arch_height, p.arch_half_width, p.wire_radius
    for x in xs:
        legs = [(np.array([x, y, f - 0.002]), np.array([x, y, H])) for y in (-w, w)]
        top = (np.array([x, -w, H]), np.array([x, w, H]))
        segs = [*legs, top]
        rails.append(segs)
        wires += [capsule_between(a, b, r) for a, b in segs]
    visual = [VisualPart(concatenate(tray), rgba=(0.45, 0.47, 0.50, 1.0)),
              VisualPart(concatenate(wires), rgba=(0.96, 0.96, 0.95, 1.0))]
    return AssetDesign(
        visual=visual,
        collision=[CollisionPart(m, convex=True) for m in [*tray, *wires]],
        mass=p.mass,
        annotations=_rack_annotations(xs, f, r, p.arch_height, w, rails),
        rest_rotation=np.eye(3),
    )
