"""Relative parallel-jaw grasp ``T_og`` on a goal target, from its mesh.

Antipodal sampling: points on the target's visual surface (with face normals) are
paired with the exit point of a ray cast from each point into the mesh along the
inward normal; a pair is a grasp when both normals lie within the friction cone of
the closing line and the width fits the gripper's stroke. For each pair, approach
directions around the closing axis are scored at both the start and the goal pose:
the gripper proxy (two open finger pads, palm and wrist as boxes sampled as points)
must stay clear of the table, the anchor's convex pieces and the target's own pieces
(apart from the pads' contact patches), approaches from above are preferred, and so
are grasps near the object's centre. On the benchmark's targets a part term from the
asset's annotations (``part_terms``) keeps grasps on the part a person would take
(a mug's cup wall near the rim, never its handle, which goes onto the branch; a
bottle's neck; the scissors' finger loops, never the 2 mm blades; a plate's rim),
and candidates are ranked by the gripper's clearance to the anchor at the goal,
where the grasp must still fit. Each candidate is tried with the jaws open wide
(``open_margins[0]`` past the width) and, where that collides, barely open, which
is what lets the lower finger slip under a plate's rim. A plate lying flat has no
antipodal pair that the gripper can reach unless its rim stands high (22 mm on the
benchmark), so its tilted rim pinches (``plate_grasp``: the lower jaw on the edge
under the rim, the upper one on its top) are scored with the same checks and
ranked with the antipodal candidates. The best candidates go to IK, which decides
reachability.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..assets.asset import Asset
from ..errors import ImEngineError
from ..geometry.se3 import inv_T, make_T, transform_points
from .plate_grasp import rim_pinch_pairs


@dataclass(frozen=True)
class GripperProxy:
    """Box model of a parallel-jaw gripper in the TCP frame (z approach, y closing) [m].

    The pads are 10 mm thick (closing direction), 22 mm wide and 50 mm long, the same
    boxes as the fallback model's: MuJoCo Menagerie's xArm gripper has 4 mm collision
    pads on fingers about 10 mm thick at the tip, so 10 mm covers pad and fingertip.

    Attributes:
        stroke: maximum jaw opening.
        pad_half: half extents (x, y, z) of a finger pad.
        pad_z: pad centre along z (the fallback xArm7's pads reach 20 mm past the TCP).
        palm_half: half extents of the palm box.
        palm_z: palm centre along z (negative: behind the TCP).
        wrist_radius: radius of the wrist column behind the palm.
        wrist_length: length of the wrist column.
        link_half: half extents of the finger link between palm and pad.
        link_z: its centre along z.
        link_y: its centre's offset outwards from the pad's inner face.
    """

    stroke: float = 0.085
    pad_half: tuple = (0.011, 0.005, 0.025)
    pad_z: float = -0.005
    palm_half: tuple = (0.025, 0.06, 0.03)
    palm_z: float = -0.097
    wrist_radius: float = 0.04
    wrist_length: float = 0.12
    link_half: tuple = (0.011, 0.004, 0.02)
    link_z: float = -0.047
    link_y: float = 0.006

    def boxes(self, opening: float) -> np.ndarray:
        """``(B, 2, 3)`` centres and half extents of the proxy's boxes (pads, links, palm) in the TCP frame."""
        ph, lh = np.array(self.pad_half), np.array(self.link_half)
        out: list = [([0, s * (opening / 2 + ph[1]), self.pad_z], ph) for s in (-1, 1)]
        out += [([0, s * (opening / 2 + self.link_y), self.link_z], lh) for s in (-1, 1)]
        out.append(([0, 0, self.palm_z], self.palm_half))
        return np.array(out, float)

    def points(self, opening: float, n: int = 6) -> np.ndarray:
        """``(P, 3)`` points filling the proxy with the jaws ``opening`` [m] apart (TCP frame)."""
        g = np.linspace(-1, 1, n)
        cube = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        ph = np.array(self.pad_half)
        pads = [cube * ph + [0, s * (opening / 2 + ph[1]), self.pad_z] for s in (-1, 1)]
        pads += [cube * self.link_half + [0, s * (opening / 2 + self.link_y), self.link_z] for s in (-1, 1)]
        palm = cube * self.palm_half + [0, 0, self.palm_z]
        wrist = cube * [self.wrist_radius, self.wrist_radius, self.wrist_length / 2]
        wrist = wrist + [0, 0, self.palm_z - self.palm_half[2] - self.wrist_length / 2]
        return np.concatenate(pads + [palm, wrist])


@dataclass
class GraspCandidate:
    """A relative grasp.

    Attributes:
        T_og: ``(4, 4)`` TCP in the object frame.
        width: object width between the jaws [m].
        score: higher is better.
        open_margin: jaw opening beyond ``width`` while approaching [m] (the proxy was checked at it).
        part: name of the part the contacts lie on (``part_terms``), ``""`` without a part model.
        anchor_clearance: smallest distance from the open gripper proxy to the anchor at the goal [m]
            (capped at 3 cm; lower bound from the anchor's convex pieces).
    """

    T_og: np.ndarray
    width: float
    score: float
    open_margin: float = 0.02
    part: str = ""
    anchor_clearance: float = 0.0


def _mug_parts(target: Asset, c: np.ndarray, p1: np.ndarray, p2: np.ndarray):
    """Cup wall only (the handle goes onto the branch and is 10 mm of rod); near the rim is better."""
    sc = target.annotations.scalars
    R, H = sc["radius"], sc["height"]
    radial = lambda p: np.linalg.norm(p[:, :2], axis=1)  # noqa: E731
    on_cup = (radial(p1) < R + 0.002) & (radial(p2) < R + 0.002)
    return on_cup, 0.6 * c[:, 2] / H, np.where(on_cup, "cup_rim", "handle")


def _bottle_parts(target: Asset, c: np.ndarray, p1: np.ndarray, p2: np.ndarray):
    """The neck (narrow part above the shoulder), strongly preferred; the body is allowed."""
    sc = target.annotations.scalars
    axis = target.annotations.axes["bottle_axis"]
    r = np.linalg.norm(c - np.outer(c @ axis, axis), axis=1)
    half_w = np.maximum(np.linalg.norm(p1 - p2, axis=1) / 2, r)
    neck = (half_w < 0.6 * sc["body_radius"]) & (c @ axis > sc["body_height"])
    return np.ones(len(c), bool), 1.5 * neck, np.where(neck, "neck", "body")


def _scissors_parts(target: Asset, c: np.ndarray, p1: np.ndarray, p2: np.ndarray):
    """Finger loops and shanks behind the pivot; the 2 mm blades are not graspable."""
    pts = target.annotations.points
    mid = (pts["loop_a_center"] + pts["loop_b_center"]) / 2
    span = float(np.linalg.norm(pts["loop_a_center"] - pts["loop_b_center"]))
    behind = (p1[:, 0] < -0.004) & (p2[:, 0] < -0.004)
    return behind, -np.linalg.norm(c[:, :2] - mid[:2], axis=1) / max(span, 1e-6), \
        np.where(behind, "loops", "blades")


def _plate_parts(target: Asset, c: np.ndarray, p1: np.ndarray, p2: np.ndarray):
    """The rim (outer fifth of the radius): anything else is out of a jaw's reach from the edge."""
    R = target.annotations.scalars["rim_radius"]
    rim = np.linalg.norm(c[:, :2], axis=1) > 0.8 * R
    return rim, np.zeros(len(c)), np.where(rim, "rim", "well")


PART_MODELS = {"mug": _mug_parts, "wine_bottle": _bottle_parts, "scissors": _scissors_parts, "plate": _plate_parts}


def part_terms(target: Asset, centres: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which contact pairs lie on a graspable part of the target, and a preference among them.

    Args:
        target: the asset (its ``kind`` picks the part model in ``PART_MODELS``; other kinds allow all).
        centres: ``(M, 3)`` contact midpoints in the object frame [m].
        d: ``(M, 3)`` second contact minus first [m].

    Returns:
        ``allowed (M,) bool``, ``bonus (M,)`` added to the score, ``part (M,)`` part names.
    """
    fn = PART_MODELS.get(target.kind)
    if fn is None:
        return np.ones(len(centres), bool), np.zeros(len(centres)), np.full(len(centres), "")
    return fn(target, centres, centres - d / 2, centres + d / 2)


class _Pieces:
    """Convex pieces as face planes with bounding boxes, for inside/clearance queries (piece frame)."""

    def __init__(self, hulls: list[trimesh.Trimesh]):
        self.planes = [(np.asarray(h.face_normals), np.einsum("ij,ij->i", h.face_normals, h.triangles[:, 0]))
                       for h in hulls]
        self.boxes = np.array([h.bounds for h in hulls]) if hulls else np.zeros((0, 2, 3))

    def __bool__(self) -> bool:
        return len(self.planes) > 0

    def plane_max(self, pts: np.ndarray, reach: float) -> list[np.ndarray]:
        """Per piece, the largest plane distance (< 0 inside) [m] of the points within ``reach`` [m] of
        its bounding box (the others are farther than ``reach`` from it)."""
        out = []
        for (n, off), (lo, hi) in zip(self.planes, self.boxes, strict=True):
            sel = np.all((pts > lo - reach) & (pts < hi + reach), axis=1)
            if sel.any():
                out.append((pts[sel] @ n.T - off).max(axis=1))
        return out


def _inside_any(pts: np.ndarray, pieces: _Pieces, margin: float) -> bool:
    """Whether any point is deeper than ``margin`` inside any convex piece (piece frame points)."""
    return any((d < -margin).any() for d in pieces.plane_max(pts, max(-margin, 0.0) + 1e-9))


def antipodal_pairs(
    target: Asset, n_points: int, stroke: float, friction: float = 0.75, seed: int = 0, n_tilt: int = 6,
) -> tuple[np.ndarray, np.ndarray]:
    """Antipodal contact pairs on the target.

    From each surface sample a ray is cast into the mesh along the inward normal and,
    to find pairs on edges and lips (a plate's rim, whose faces meet at large angles),
    along ``n_tilt`` directions tilted by 0.8 of the cone half-angle around it; each
    point where the ray leaves the mesh is a second contact.

    Args:
        target: the asset (its visual mesh is ray cast).
        n_points: surface samples.
        stroke: maximum jaw opening [m].
        friction: friction coefficient defining the cone half-angle ``atan(friction)``. The default
            is half the fallback gripper pads' coefficient (1.5; MuJoCo takes the larger of the two
            geoms' coefficients), a safety margin of two.
        seed: sampling seed.
        n_tilt: tilted ray directions per sample (0: the inward normal only).

    Returns:
        ``centres (M, 3)``: midpoints of the contact pairs, and ``d (M, 3)``: second contact
        minus first (the closing direction times the width), both in the object frame [m].
    """
    mesh = target.mesh
    pts, fid = trimesh.sample.sample_surface(mesh, n_points, seed=seed)
    nrm = mesh.face_normals[fid]
    half = np.arctan(friction)
    dirs = [-nrm]
    if n_tilt:
        t1 = np.cross(nrm, [1.0, 0, 0])
        t1[np.linalg.norm(t1, axis=1) < 0.1] = np.cross(nrm[np.linalg.norm(t1, axis=1) < 0.1], [0, 1.0, 0])
        t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
        t2 = np.cross(nrm, t1)
        tilt = 0.8 * half
        for phi in np.linspace(0, 2 * np.pi, n_tilt, endpoint=False):
            side = np.cos(phi) * t1 + np.sin(phi) * t2
            dirs.append(-np.cos(tilt) * nrm + np.sin(tilt) * side)
    k = len(dirs)
    ray_d = np.concatenate(dirs)
    p_all, n_all = np.tile(pts, (k, 1)), np.tile(nrm, (k, 1))
    # Every exit along the ray is a candidate second contact: the first one pinches a wall or lip,
    # later ones enclose hollow parts (a tube's both walls).
    loc, ray_idx, tri = mesh.ray.intersects_location(p_all - n_all * 1e-4, ray_d, multiple_hits=True)
    if len(loc) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    p1, n1 = p_all[ray_idx], n_all[ray_idx]
    n2 = mesh.face_normals[tri]
    d = loc - p1
    w = np.linalg.norm(d, axis=1)
    cos_cone = np.cos(half)
    u = d / np.maximum(w[:, None], 1e-12)
    ok = (w > 0.002) & (w < stroke - 0.01)
    ok &= (np.einsum("ij,ij->i", -n1, u) > cos_cone) & (np.einsum("ij,ij->i", n2, u) > cos_cone)
    return (p1[ok] + loc[ok]) / 2, d[ok]


def _verts_in_boxes(v_g: np.ndarray, boxes: np.ndarray, inflate: float) -> bool:
    """Whether any vertex ``(N, 3)`` (TCP frame) lies inside a proxy box grown by ``inflate`` [m]; with the
    proxy's points inside the pieces this catches a thin rim or blade passing between the points."""
    return any(np.all(np.abs(v_g - c) < h + inflate, axis=1).any() for c, h in boxes)


def _swept_hits(T_og: np.ndarray, pts: np.ndarray, z: np.ndarray, back: float, tgt: "_Pieces", clearance: float,
                T_wo_start: np.ndarray, z_min: float, v_g: np.ndarray, boxes: np.ndarray) -> bool:
    """Whether the proxy ``pts`` (TCP frame), backed off ``back`` [m] along the approach ``z`` (object frame)
    from the grasp ``T_og``, is within ``clearance`` of the target or below ``z_min`` at the start pose
    (``v_g``: the target's collision vertices in the TCP frame of the grasp)."""
    p_o = transform_points(T_og, pts) - back * z
    return bool(np.any(transform_points(T_wo_start, p_o)[:, 2] < z_min) or _inside_any(p_o, tgt, -clearance)
                or _verts_in_boxes(v_g + [0.0, 0.0, back], boxes, clearance))


def _signed_clearance(pts: np.ndarray, pieces: _Pieces, cap: float) -> float:
    """Smallest over points and convex pieces of the largest plane distance (a lower bound on the
    Euclidean distance outside a piece, minus the depth inside) [m], capped at ``cap``."""
    return float(min([cap] + [d.min() for d in pieces.plane_max(pts, cap)]))


def sample_grasps(
    target: Asset, T_wo_start: np.ndarray, T_wo_goal: np.ndarray, anchor: Asset | None, T_wa: np.ndarray | None,
    gripper: GripperProxy = GripperProxy(), n_points: int = 600, n_approach: int = 12, clearance: float = 0.001,
    table_z: float = 0.0, seed: int = 0, max_candidates: int = 20, depths: tuple = (0.0, 0.008, 0.016, 0.019),
    table_clearance: float = 0.001, anchor_clearance: float = 0.001,
    n_pairs: int = 150, per_pair: int = 3, proxy_n: int = 5, open_margins: tuple = (0.02, 0.006),
    w_anchor: float = 0.5, parts: bool = True, min_distance: float = 0.015, min_angle_deg: float = 30.0,
    approach_sweep: tuple = (0.005, 0.015, 0.03, 0.05, 0.08),
    rim_pinch: bool = True, pinch_open_margins: tuple = (0.006, 0.004), pinch_table_clearance: float = 0.0,
) -> list[GraspCandidate]:
    """Scored collision-free grasps, best first.

    Thin or lying objects (a plate flat on the table, a tube on its side) can only be
    taken from above with the pads' tips near the table, so each pair is also tried
    with the TCP backed off along the approach axis by ``depths`` (the contact then
    lies on the pads' outer part), and pairs whose closing axis is horizontal at the
    start pose (the ones a top-down approach can use) are tried first. Pairs off the
    target's graspable parts (``part_terms``) are dropped.

    Args:
        target: the grasped asset.
        T_wo_start: ``(4, 4)`` target start pose in the world.
        T_wo_goal: ``(4, 4)`` validated goal pose.
        anchor: the anchor asset (``None``: no anchor).
        T_wa: ``(4, 4)`` anchor pose.
        gripper: gripper proxy geometry.
        n_points: surface samples for antipodal pairs.
        n_approach: approach directions tried around each closing axis.
        clearance: the open proxy must keep this far from the target's pieces [m] (at the grasp and along
            the approach).
        table_z: height of the table top [m].
        seed: sampling seed.
        max_candidates: how many to return.
        table_clearance: the proxy must keep this far above the table [m].
        anchor_clearance: and this far from the anchor's pieces at the goal [m]; when no candidate does,
            grazing ones (outside the pieces, margin 0) are returned instead.
        depths: TCP offsets behind the contact midpoint along the approach axis [m].
        n_pairs: contact pairs tried (after deduplication on a 5 mm grid).
        per_pair: at most this many candidates (approach, depth) kept per contact pair.
        proxy_n: proxy sampling points per box edge.
        open_margins: jaw openings beyond the width tried in turn, widest first [m].
        w_anchor: score per 3 cm of proxy clearance to the anchor at the goal.
        parts: apply the part model.
        min_distance: candidates whose TCP lies closer than this [m] to a better one's ...
        min_angle_deg: ... with approach axes within this angle go to the back of the list.
        approach_sweep: back-offs along the approach axis [m] at which the open proxy must also be clear of
            the target and the table (the straight approach from the pre-grasp; 8 cm in ``PlanSettings``).
        rim_pinch: on plates, also score the tilted rim pinches of ``plate_grasp.rim_pinch_pairs`` (part
            ``rim_pinch``), whose edge contact face sampling cannot produce.
        pinch_open_margins: jaw openings beyond the width tried for them [m] (a pinch 5 mm wide on an edge
            10-18 mm above the table leaves no room for the 20 mm of ``open_margins[0]``).
        pinch_table_clearance: their proxy's clearance above the table [m]: 0 lets the lower jaw's tip rest on
            the table beside the rim (touching, not entering it), where it wedges under the edge.

    Returns:
        Candidates sorted by score (empty when none is feasible).
    """
    # Pairs along the inward normals first; tilted rays (rims, edges) only when those give nothing.
    out: list[GraspCandidate] = []
    # When nothing keeps ``anchor_clearance`` from the anchor at the goal, grazing grasps (proxy outside the
    # anchor's pieces, closer than the margin) are tried: scissors hanging by one loop on a thin bar leave the
    # other loop under 1 mm from the bar, and the replay judges the contact.
    pinch = None
    if parts and rim_pinch and target.kind == "plate":
        pinch = rim_pinch_pairs(target, gripper.pad_z + gripper.pad_half[2])
    for a_clear in dict.fromkeys((anchor_clearance, min(anchor_clearance, 0.0))):
        extra: list[GraspCandidate] = []
        if pinch is not None and len(pinch[0]):
            c_p, d_p, depth_p = pinch
            extra = _score_pairs(c_p, d_p, np.zeros(len(c_p)), np.full(len(c_p), "rim_pinch"), target, T_wo_start,
                                 T_wo_goal, anchor, T_wa, gripper, n_approach, clearance, table_z,
                                 pinch_table_clearance, a_clear, (depth_p,), n_pairs, per_pair, proxy_n,
                                 pinch_open_margins, w_anchor, approach_sweep)
        for n_tilt in (0, 6):
            centres, d = antipodal_pairs(target, n_points, gripper.stroke, seed=seed, n_tilt=n_tilt)
            if len(centres):
                allowed, bonus, part = part_terms(target, centres, d) if parts else \
                    (np.ones(len(centres), bool), np.zeros(len(centres)), np.full(len(centres), ""))
                out = _score_pairs(centres[allowed], d[allowed], bonus[allowed], part[allowed], target, T_wo_start,
                                   T_wo_goal, anchor, T_wa, gripper, n_approach, clearance, table_z,
                                   table_clearance, a_clear, depths, n_pairs, per_pair, proxy_n, open_margins,
                                   w_anchor, approach_sweep)
            if out:
                break
        out = sorted(out + extra, key=lambda c: -c.score)
        if out:
            break
    return _diverse(out, max_candidates, min_distance, min_angle_deg)


def _diverse(cands: list[GraspCandidate], n: int, min_distance: float, min_angle_deg: float) -> list[GraspCandidate]:
    """Best-first selection that skips candidates within ``min_distance`` [m] (TCP position) and
    ``min_angle_deg`` (approach axis) of one already taken; the skipped ones fill up the rest."""
    taken: list[GraspCandidate] = []
    rest: list[GraspCandidate] = []
    cos_min = np.cos(np.radians(min_angle_deg))
    for c in cands:
        if any(np.linalg.norm(c.T_og[:3, 3] - t.T_og[:3, 3]) < min_distance and c.T_og[:3, 2] @ t.T_og[:3, 2] > cos_min
               for t in taken):
            rest.append(c)
        else:
            taken.append(c)
    return (taken + rest)[:n]


def _score_pairs(centres, d, bonus, part, target, T_wo_start, T_wo_goal, anchor, T_wa, gripper, n_approach,
                 clearance, table_z, table_clearance, anchor_clearance, depths, n_pairs, per_pair, proxy_n,
                 open_margins, w_anchor, approach_sweep) -> list[GraspCandidate]:
    if len(centres) == 0:
        return []
    widths = np.linalg.norm(d, axis=1)
    y = d / widths[:, None]
    tgt_hs = _Pieces(target.collision)
    tgt_v = np.concatenate([np.asarray(h.vertices) for h in target.collision])
    anc_hs = _Pieces(anchor.collision) if anchor is not None else _Pieces([])
    T_ao_goal = np.linalg.inv(T_wa) @ T_wo_goal if anchor is not None else None
    com = target.mesh.bounds.mean(axis=0)
    size = float(np.linalg.norm(np.ptp(target.mesh.bounds, axis=0)))
    # A horizontal closing axis at the start first, then near the centre; 5 mm grid dedup. The preferred
    # parts' best pairs are added on top, not instead: a bottle's neck may be blocked by the rack at the goal,
    # and its body must still be tried (the neck alone may take the whole budget).
    tilt = np.abs((y @ T_wo_start[:3, :3].T)[:, 2])
    prio = tilt + np.linalg.norm(centres - com, axis=1) / max(size, 1e-6)
    idx: list[int] = []
    for pr, n in ((prio, n_pairs), (prio - bonus, n_pairs // 2)):
        order = np.argsort(pr, kind="stable")
        _, keep = np.unique(np.round(centres[order] / 0.005), axis=0, return_index=True)
        idx += [int(i) for i in order[np.sort(keep)][:n] if i not in idx]
    out: list[GraspCandidate] = []
    down = np.array([0.0, 0.0, -1.0])
    down_o = T_wo_start[:3, :3].T @ down
    cap = 0.03
    for i in idx:
        yi = y[i]
        # Approach angle 0 is the steepest top-down approach at the start pose.
        a = down_o - (down_o @ yi) * yi
        if np.linalg.norm(a) < 1e-3:
            a = np.cross(yi, [1.0, 0, 0]) if abs(yi[0]) < 0.9 else np.cross(yi, [0, 1.0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(yi, a)
        proxies = [(m, gripper.points(min(gripper.stroke, widths[i] + m), proxy_n)) for m in open_margins
                   if widths[i] + m <= gripper.stroke + 1e-9 or m == open_margins[-1]]
        mine: list[GraspCandidate] = []
        for th in np.linspace(0, 2 * np.pi, n_approach, endpoint=False):
            z = np.cos(th) * a + np.sin(th) * b
            R = np.stack([np.cross(yi, z), yi, z], axis=1)
            up = sum(float((T[:3, :3] @ z) @ down) for T in (T_wo_start, T_wo_goal))
            found = None
            for depth in depths:
                T_og = make_T(R, centres[i] - depth * z)
                for margin, pts in proxies:
                    p_o = transform_points(T_og, pts)
                    if any(np.any(transform_points(T, p_o)[:, 2] < table_z + table_clearance)
                           for T in (T_wo_start, T_wo_goal)):
                        continue
                    # The open pads stand off the contacts, so the proxy must keep ``clearance`` from the target,
                    # here and all along the straight approach from the pre-grasp stand-off: a pad that sweeps
                    # through a plate's rim on the way in lifts the plate off the table before the jaws close.
                    v_g = transform_points(inv_T(T_og), tgt_v)
                    boxes = gripper.boxes(min(gripper.stroke, widths[i] + margin))
                    if any(_swept_hits(T_og, pts, z, sweep, tgt_hs, clearance, T_wo_start, table_z + table_clearance,
                                       v_g, boxes) for sweep in (0.0,) + tuple(approach_sweep)):
                        continue
                    c_anchor = cap
                    if anc_hs and T_ao_goal is not None:
                        p_a = transform_points(T_ao_goal, p_o)
                        if _inside_any(p_a, anc_hs, -anchor_clearance):
                            continue
                        c_anchor = _signed_clearance(p_a, anc_hs, cap)
                    found = (T_og, depth, margin, c_anchor)
                    break
                if found:
                    break  # the shallowest feasible depth for this approach
            if found is None:
                continue
            T_og, depth, margin, c_anchor = found
            score = up - 2.0 * float(np.linalg.norm(centres[i] - com)) / max(size, 1e-6) - 5.0 * depth \
                + float(bonus[i]) + w_anchor * max(c_anchor, 0.0) / cap
            mine.append(GraspCandidate(T_og, float(widths[i]), score, margin, str(part[i]), c_anchor))
        mine.sort(key=lambda c: -c.score)
        out.extend(mine[:per_pair])
    out.sort(key=lambda c: -c.score)
    return out


def path_anchor_clearance(
    T_og: np.ndarray, opening: float, path: np.ndarray, anchor: Asset, T_wa: np.ndarray,
    gripper: GripperProxy = GripperProxy(), cap: float = 0.03, proxy_n: int = 5,
) -> float:
    """Smallest signed clearance [m] (capped at ``cap``, negative inside) between the gripper proxy holding
    the object at ``T_og`` (jaws ``opening`` [m] apart) and the anchor's convex pieces over the object poses
    ``path`` (``(K, 4, 4)``, e.g. the insertion path).

    ``sample_grasps`` checks the proxy at the goal only. Where the object leaves the goal along a thin part
    of the anchor, a grasp can be clear at the goal and still have to pass through the anchor on the way:
    scissors' loops slide off a bar's free end, while a loop grasp that holds them from behind the bar's post
    (the side that is up at the start), palm 1 mm from it, would have the palm cross the post.
    """
    pieces = _Pieces(anchor.collision)
    if not pieces:
        return cap
    pts = gripper.points(opening, proxy_n)
    T_aw = inv_T(T_wa)
    return float(min(_signed_clearance(transform_points(T_aw @ T_wo @ T_og, pts), pieces, cap)
                     for T_wo in np.asarray(path, float)))


def best_grasp(*args, **kwargs) -> GraspCandidate:
    """The top ``sample_grasps`` candidate; raises ``ImEngineError`` when there is none."""
    c = sample_grasps(*args, **kwargs)
    if not c:
        raise ImEngineError("no collision-free antipodal grasp fits the gripper on this target")
    return c[0]
