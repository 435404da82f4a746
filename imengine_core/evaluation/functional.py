"""Automated functional-grasp score per category (paper Appendix A.4, "Functionality Criteria").

The paper's functional score comes from 5 human annotators; this module encodes
the written criteria as geometric tests on the final grasp's hand-object contacts
against the asset's annotated functional regions (``Annotations.regions``, object
frame). A grasp is functional only if it lifted (``lifted``) and passes its
category's test. Thresholds [m]:

- ``ADJACENT = 0.01``: "on or immediately adjacent to" a region — the contact point
  lies within 1 cm of the region (``Region.distance``).
- ``ON = 0.003``: "contacting" a region strictly — within 3 mm (the contact point of
  a capsule fingertip lies on the object surface; regions carry a 2 mm pad).
- power drill: an index-fingertip contact within ``ADJACENT`` of ``trigger`` and at
  least 2 of the other fingers (thumb, middle, ring, little) with a contact within
  ``ADJACENT`` of ``handle``.
- trigger sprayer: an index-fingertip contact within ``ON`` of ``trigger``.
- spray bottle: an index-fingertip contact within ``ADJACENT`` of ``pump_button``
  and at least 1 other finger (or the palm) touching ``body`` or ``neck``
  within ``ADJACENT``.
- wine glass: at least one contact within ``ON`` of ``stem`` or ``lower_bowl``
  (the contact is not only on the base).
- paper cup: (a) wrap: the thumb and at least 2 other fingers touch ``body``
  within ``ON``, and the thumb opposes them: the angle about the cup axis between
  the thumb contact and the fingers' mean contact direction is ≥ 90°; or
  (b) top-down: thumb and at least 2 other fingers touch ``upper_body`` or ``rim``
  within ``ON`` and every hand contact is above the body centre (no base-only or
  low pinch). A grasp touching only ``base`` fails both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..assets.asset import Annotations, Asset

ADJACENT = 0.01
ON = 0.003
THUMB, INDEX, MIDDLE, RING, LITTLE, PALM = 0, 1, 2, 3, 4, 5


@dataclass(frozen=True)
class GraspContacts:
    """The final grasp's hand-object contacts in the object frame.

    Attributes:
        points_o: ``(N, 3)`` contact points [m].
        finger: ``(N,)`` finger id per contact: 0 thumb .. 4 little, 5 palm/wrist.
        is_tip: ``(N,)`` the contact is on the finger's distal (fingertip) link.
        lifted: the grasp passed the lift test.
    """

    points_o: np.ndarray
    finger: np.ndarray
    is_tip: np.ndarray
    lifted: bool


@dataclass(frozen=True)
class FunctionalResult:
    """Outcome: ``functional`` and the measured quantities behind it."""

    category: str
    functional: bool
    reason: str
    details: dict


def _near(c: GraspContacts, ann: Annotations, region: str, tol: float, fingers=None, tips_only=False) -> np.ndarray:
    """Mask of contacts within ``tol`` of ``region`` (optionally of given fingers / tips)."""
    if region not in ann.regions:
        raise KeyError(f"annotations have no region '{region}'; regions: {sorted(ann.regions)}")
    if len(c.points_o) == 0:
        return np.zeros(0, bool)
    m = ann.regions[region].distance(c.points_o) <= tol
    if fingers is not None:
        m &= np.isin(c.finger, list(fingers))
    if tips_only:
        m &= c.is_tip
    return m


def _fingers(c: GraspContacts, mask: np.ndarray) -> set[int]:
    return {int(f) for f in c.finger[mask]}


def functional_score(category: str, contacts: GraspContacts, ann: Annotations) -> FunctionalResult:
    """Applies the category's functional criterion (see the module docstring).

    Args:
        category: ``power_drill``, ``trigger_sprayer``, ``spray_bottle``, ``wine_glass`` or ``paper_cup``.
        contacts: the final grasp's contacts.
        ann: the object's annotations.

    Returns:
        ``FunctionalResult``.

    Raises:
        ValueError: unknown category.
    """
    if category not in CRITERIA:
        raise ValueError(f"grasp_category '{category}' has no functional criterion; known: {sorted(CRITERIA)}")
    if not contacts.lifted:
        return FunctionalResult(category, False, "did not lift", {})
    ok, reason, details = CRITERIA[category](contacts, ann)
    return FunctionalResult(category, bool(ok), reason, details)


def _power_drill(c, ann):
    index_on = _near(c, ann, "trigger", ADJACENT, fingers=[INDEX], tips_only=True).any()
    grip = _fingers(c, _near(c, ann, "handle", ADJACENT, fingers=[THUMB, MIDDLE, RING, LITTLE]))
    ok = index_on and len(grip) >= 2
    return ok, ("index on trigger, grip wrapped" if ok else
                f"index on trigger: {index_on}; other fingers on handle: {sorted(grip)}"), \
        {"index_on_trigger": bool(index_on), "grip_fingers": sorted(grip)}


def _trigger_sprayer(c, ann):
    index_on = _near(c, ann, "trigger", ON, fingers=[INDEX], tips_only=True).any()
    return index_on, ("index on trigger" if index_on else "index fingertip does not contact the trigger"), \
        {"index_on_trigger": bool(index_on)}


def _spray_bottle(c, ann):
    index_on = _near(c, ann, "pump_button", ADJACENT, fingers=[INDEX], tips_only=True).any()
    others = [THUMB, MIDDLE, RING, LITTLE, PALM]
    body = _fingers(c, _near(c, ann, "body", ADJACENT, fingers=others)
                    | _near(c, ann, "neck", ADJACENT, fingers=others))
    ok = index_on and len(body) >= 1
    return ok, ("index on pump, body held" if ok else f"index on pump: {index_on}; body fingers: {sorted(body)}"), \
        {"index_on_pump": bool(index_on), "body_fingers": sorted(body)}


def _wine_glass(c, ann):
    n = int((_near(c, ann, "stem", ON) | _near(c, ann, "lower_bowl", ON)).sum())
    return n > 0, ("holds stem / lower bowl" if n else "no contact on stem or lower bowl"), {"n_stem_contacts": n}


def _paper_cup(c, ann):
    axis = ann.axes.get("cup_axis", np.array([0.0, 0.0, 1.0]))
    centre = ann.points.get("body_center", np.zeros(3))
    body = _near(c, ann, "body", ON)
    th, fi = body & (c.finger == THUMB), body & np.isin(c.finger, [INDEX, MIDDLE, RING, LITTLE])
    wrap, angle = False, 0.0
    if th.any() and len(_fingers(c, fi)) >= 2:
        def radial(p):
            v = p - centre
            v = v - np.outer(v @ axis, axis)
            return v.mean(0)
        a, b = radial(c.points_o[th]), radial(c.points_o[fi])
        angle = float(np.degrees(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12), -1, 1))))
        wrap = angle >= 90.0
    top = _near(c, ann, "upper_body", ON) | _near(c, ann, "rim", ON)
    high = bool(len(c.points_o)) and bool(np.all((c.points_o - centre) @ axis > 0))
    topdown = (bool((top & (c.finger == THUMB)).any())
               and len(_fingers(c, top & (c.finger != THUMB) & (c.finger != PALM))) >= 2 and high)
    ok = wrap or topdown
    return ok, ("wrap grasp" if wrap else "top-down rim grasp" if topdown else "neither a wrap nor a rim grasp"), \
        {"thumb_angle_deg": angle, "wrap": wrap, "topdown": topdown}


CRITERIA = {
    "power_drill": _power_drill,
    "trigger_sprayer": _trigger_sprayer,
    "spray_bottle": _spray_bottle,
    "wine_glass": _wine_glass,
    "paper_cup": _paper_cup,
}


def contacts_from_rollout(rollout) -> GraspContacts:
    """``GraspContacts`` of a ``physics.grasp_types.Rollout`` (its contacts at the end of the lift).

    Fingertip contacts are those of the distal links; the rollout records them per
    finger, so a contact counts as a tip contact when its finger's tip touches and
    the point is within 2 cm of that fingertip.
    """
    pts, fing = rollout.contact_points_o, rollout.contact_finger
    is_tip = np.zeros(len(pts), bool)
    for i, (p, f) in enumerate(zip(pts, fing, strict=True)):
        if f < 5 and rollout.tip_touch[f]:
            is_tip[i] = np.linalg.norm(p - rollout.tip_points_o[f]) <= 0.02
    return GraspContacts(points_o=pts, finger=fing, is_tip=is_tip, lifted=bool(rollout.L))


def functional_check(category: str, asset: Asset, rollout) -> FunctionalResult | None:
    """The category's functional rule on a validated grasp's final contacts (``None`` without a grasp).

    ``rollout`` is a banked ``physics.grasp_types.Rollout``, or its fields read back from
    ``grasp.json`` (``physics.validated_grasp.rollout_from_record``).
    """
    if rollout is None:
        return None
    return functional_score(category, contacts_from_rollout(rollout), asset.annotations)
