"""``grasp.json``: the record of a validated grasp, one schema for the build and the benchmarks.

Written by the build's ``grasp_validate`` stage and by each method of a grasp benchmark trial;
read by the functional evaluation, the dataset writer and ``imengine bench arm-hand``.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from .grasp_pipeline import GraspValidation, contact_counts


def validated_grasp_record(v: GraspValidation) -> dict:
    """The search's counts and, when a grasp was banked (``ok``), its wrist pose, joints and contacts."""
    s, b = v.search, v.best
    record = {"method": v.method, "candidates": s.n_candidates, "collision": s.n_collision, "lift": s.n_lift,
              "lift_without_contacts": s.n_lift_without_contacts, "banked": len(s.banked),
              "candidates_per_s": s.candidates_per_s, "ok": b is not None}
    if b is not None:
        record.update(T_wr=b.T_wr.tolist(), q_pre=b.q_pre.tolist(), q_post=b.q_post.tolist(),
                      lift_height_m=b.z_lift, reward=b.reward, tip_contacts=b.tip_touch.tolist(),
                      contact_counts=contact_counts(b).tolist(), contact_points_o=b.contact_points_o.tolist(),
                      contact_finger=b.contact_finger.tolist(), tip_points_o=b.tip_points_o.tolist())
    return record


def rollout_from_record(record: dict) -> SimpleNamespace:
    """The fields of the banked rollout that the functional rules read, from a ``grasp.json`` record."""
    return SimpleNamespace(contact_points_o=np.asarray(record["contact_points_o"], float).reshape(-1, 3),
                           contact_finger=np.asarray(record["contact_finger"], int),
                           tip_touch=np.asarray(record["tip_contacts"], bool),
                           tip_points_o=np.asarray(record["tip_points_o"], float), L=True, banked=True)


def banked_grasp(record: dict) -> tuple[dict | None, str]:
    """``T_wr``, ``q_pre``, ``q_post`` of a record's banked grasp, or ``None`` and why there is none."""
    if not record.get("ok"):
        return None, (f"no banked grasp among {record.get('candidates', 0)} candidates"
                      if "candidates" in record else "not a grasp.json record")
    missing = [k for k in ("T_wr", "q_pre", "q_post") if k not in record]
    if missing:
        return None, f"the record has no {', '.join(missing)}"
    return {k: record[k] for k in ("T_wr", "q_pre", "q_post")}, ""
