"""mink IK on the fallback xArm7: reachable targets within 1 mm / 1 deg, unreachable ones reported."""

import time

import numpy as np
import pytest

from imengine_core.assets import primitives as P
from imengine_core.assets.asset import AssetDesign, CollisionPart, VisualPart
from imengine_core.assets.registry import AssetParams, build_asset, register, registry
from imengine_core.geometry.se3 import make_T, pose_error_rotvec, rot_z
from imengine_core.robots.xarm7 import fallback_xarm7
from imengine_core.sim.scene import SceneLayout, SceneObject
from imengine_core.trajectory.arm_ik import ArmIKSettings, arm_ik, set_opening
from imengine_core.trajectory.arm_plan import PHASES, PlanSettings
from imengine_core.trajectory.arm_scene import build_arm_scene, set_arm
from imengine_core.trajectory.grasp_pose import sample_grasps
from imengine_core.trajectory.pick_and_place import plan_pick_and_place


class _Empty(AssetParams):
    pass


if "_arm_test_box" not in registry():
    @register("_arm_test_box", _Empty)
    def _box(p) -> AssetDesign:
        m = P.box([0.04, 0.04, 0.06], center=(0, 0, 0.03))
        return AssetDesign([VisualPart(m)], [CollisionPart(m, convex=True)], mass=0.1)

    @register("_arm_test_shelf", _Empty)
    def _shelf(p) -> AssetDesign:
        top = P.box([0.16, 0.16, 0.02], center=(0, 0, 0.11))
        post = P.box([0.04, 0.04, 0.10], center=(0, 0, 0.05))
        return AssetDesign([VisualPart(top), VisualPart(post)],
                           [CollisionPart(top, convex=True), CollisionPart(post, convex=True)], mass=2.0)


T_START = make_T(t=[0.12, 0.12, 0.0])
T_WA = make_T(t=[-0.02, -0.08, 0.0])
T_GOAL = make_T(rot_z(0.3), [-0.02, -0.08, 0.12])  # the box standing on the shelf, turned 17 deg


def make_layout(cache_dir):
    box = build_asset("_arm_test_box", {}, cache_dir)
    shelf = build_asset("_arm_test_shelf", {}, cache_dir)
    return SceneLayout([SceneObject("anchor", shelf, T_WA, fixed=True), SceneObject("target", box, T_START)])


def vertical_insertion(T_goal, height=0.08, n=9):
    """Object poses from ``height`` above the goal straight down into it."""
    return np.stack([make_T(t=[0, 0, z]) @ T_goal for z in np.linspace(height, 0.0, n)])


@pytest.fixture(scope="module")
def arm(cache_dir):
    return build_arm_scene(make_layout(cache_dir), fallback_xarm7())


def test_base_is_beside_the_scene_at_plus_y(arm):
    assert arm.T_wb[1, 3] > 0.3 and abs(arm.T_wb[2, 3]) < 1e-9


def test_ik_reaches_targets_within_1mm_1deg(arm):
    ik = arm_ik(arm)
    rng = np.random.default_rng(0)
    d = arm.scene.data
    set_arm(arm, d, arm.robot.home)
    times = []
    for _ in range(5):
        T = make_T(rot_z(rng.uniform(-1, 1)) @ np.diag([1.0, -1.0, -1.0]),
                   [rng.uniform(-0.1, 0.15), rng.uniform(-0.1, 0.15), rng.uniform(0.15, 0.3)])
        t0 = time.perf_counter()
        res = ik.solve(T, arm.robot.home)
        times.append(time.perf_counter() - t0)
        assert res.ok, res.reason
        set_arm(arm, d, res.q)
        dp, dr = pose_error_rotvec(arm.tcp_pose(d), T)  # checked by forward kinematics, not the solver's word
        assert dp <= 1e-3 and dr <= 1.0
        lo, hi = arm.model.jnt_range[[arm.model.jnt_qposadr.tolist().index(a) for a in arm.qadr]].T
        assert np.all(res.q >= lo - 1e-6) and np.all(res.q <= hi + 1e-6)
    print(f"IK from home: {np.mean(times) * 1e3:.1f} ms per target")


def test_unreachable_target_is_an_ik_failure(arm):
    ik = arm_ik(arm)
    far = make_T(np.diag([1.0, -1.0, -1.0]), arm.T_wb[:3, 3] + [0.0, -1.3, 0.3])  # 1.3 m away; reach 0.7 m
    res = ik.solve(far, arm.robot.home)
    assert not res.ok and res.pos_err > 0.3 and "not reached" in res.reason


def test_collision_limit_keeps_the_gripper_out_of_the_shelf(arm):
    # Asking the TCP to go 3 cm into the shelf top: IK stops short instead of penetrating.
    ik = arm_ik(arm)
    T = make_T(np.diag([1.0, -1.0, -1.0]), T_WA[:3, 3] + [0.0, 0.0, 0.09])
    res = ik.solve(T, arm.robot.home)
    assert not res.ok


def test_pick_and_place_plan(arm):
    cands = sample_grasps(arm.scene.layout.objects[1].asset, T_START, T_GOAL, arm.scene.layout.objects[0].asset, T_WA)
    assert cands, "no grasp candidates on a 4 cm box"
    g = cands[0]
    assert 0.035 < g.width < 0.045
    plan = plan_pick_and_place(arm, T_START, vertical_insertion(T_GOAL), g.T_og, g.width)
    assert plan.ok, plan.reason
    assert plan.pos_err.max() <= 1e-3 and plan.rot_err_deg.max() <= 1.0
    names = [PHASES[p] for p in plan.phase]
    assert names[0] == "home" and names[-1] == "retreat"
    assert plan.grasp_index < plan.release_index
    # Closed exactly between grasp and release: the jaws commanded just inside the grasp width.
    held = arm.robot.gripper_ctrl(g.width - PlanSettings().squeeze)
    assert held < arm.robot.gripper_ctrl(g.width)
    closed = np.isclose(plan.gripper, held)
    assert closed[plan.grasp_index:plan.release_index].all() and not closed[:plan.grasp_index].any()
    assert not closed[plan.release_index:].any()
    # Chain-seeded: consecutive waypoints are close in joint space (no flips).
    assert np.abs(np.diff(plan.q[2:], axis=0)).max() < 0.3
    print(f"IK {1e3 * plan.ik_seconds[1:].mean():.2f} ms per waypoint over {len(plan.q) - 1} waypoints")


def test_unreachable_goal_reports_the_failing_phase(arm):
    far_goal = make_T(t=[0.0, -0.9, 0.12])
    T_og = make_T(np.diag([1.0, -1.0, -1.0]), [0, 0, 0.03])
    plan = plan_pick_and_place(arm, T_START, vertical_insertion(far_goal), T_og, 0.04)
    assert not plan.ok and "IK failed" in plan.reason and ("carry" in plan.reason or "insert" in plan.reason)


def test_candidate_bases_start_with_the_default_and_cover_both_sides(arm):
    from imengine_core.trajectory.base_placement import candidate_base_poses, default_base_pose

    layout = arm.scene.layout
    bases = candidate_base_poses(layout)
    assert np.allclose(bases[0], default_base_pose(layout))
    ys = np.array([T[1, 3] for T in bases])
    assert (ys > 0.2).any() and (ys < -0.2).any()
    # Every base faces the scene: its x axis points towards the objects' mean y.
    for T in bases:
        assert T[:3, 0] @ [0, -np.sign(T[1, 3]), 0] > 0.99


def test_loose_tolerance_still_converges_tightly_when_reachable(arm):
    ik = arm_ik(arm)
    d = arm.scene.data
    set_arm(arm, d, arm.robot.home)
    T = arm.tcp_pose(d) @ make_T(t=[0.05, 0.0, 0.03])
    res = ik.solve(T, arm.robot.home, pos_tol=0.05, rot_tol_deg=10.0)
    assert res.ok and res.pos_err <= 1e-3


def test_carry_goes_over_the_anchor_unless_told_otherwise(arm):
    from imengine_core.trajectory.arm_plan import cartesian_targets
    from imengine_core.trajectory.free_path import over_the_top_height

    T_og = make_T(np.diag([1.0, -1.0, -1.0]), [0, 0, 0.03])
    path = vertical_insertion(T_GOAL, height=0.02, n=3)
    z_over = over_the_top_height(arm, path[0], T_og, "target", 0.04)
    # The held box's bottom clears the shelf top (z = 0.12) by 4 cm.
    assert np.isclose(z_over - (path[0] @ T_og)[2, 3] + path[0][2, 3], 0.12 + 0.04, atol=1e-6)
    carry = PHASES.index("carry")
    for over, expect_above in ((True, True), (False, False)):
        tg, ph = cartesian_targets(T_START, path, T_og, PlanSettings(over_the_top=over), z_over if over else None)
        zs = [T[2, 3] for T, p in zip(tg, ph, strict=True) if p == carry]
        assert (max(zs) >= z_over - 1e-9) == expect_above


def test_midpoint_bases_face_the_points_to_reach(arm):
    from imengine_core.trajectory.base_placement import candidate_base_poses

    layout = arm.scene.layout
    reach = np.array([[0.8, 0.0, 0.0], [0.8, 0.4, 0.1]])  # both bases clear of the shelf and the box
    bases = candidate_base_poses(layout, reach=reach)
    mid = reach[:, :2].mean(axis=0)
    near = [T for T in bases[1:3] if np.isclose(np.linalg.norm(T[:2, 3] - mid), 0.35)]
    assert len(near) == 2
    for T in near:
        assert T[:2, 0] @ (mid - T[:2, 3]) / 0.35 > 0.99


def test_grasp_bases_reach_every_pose_and_stand_clear(arm):
    from imengine_core.trajectory.base_placement import (
        COMFORT_REACH,
        SHOULDER_Z,
        TCP_OFFSET,
        grasp_base_poses,
    )

    layout = arm.scene.layout
    down = np.diag([1.0, -1.0, -1.0])
    T_wg = np.stack([make_T(down, T_START[:3, 3] + [0, 0, 0.03]), make_T(down, T_GOAL[:3, 3] + [0, 0, 0.03])])
    bases = grasp_base_poses(layout, T_wg, n=3)
    assert bases
    flange = T_wg[:, :3, 3] - TCP_OFFSET * T_wg[:, :3, 2]
    for T in bases:
        shoulder = T[:3, 3] + [0, 0, SHOULDER_Z]
        assert np.linalg.norm(flange - shoulder, axis=1).max() <= COMFORT_REACH
        assert np.linalg.norm(T[:2, 3] - T_WA[:2, 3]) > 0.08  # not on the shelf's footprint
    # Out of reach of any base: none is offered.
    far = T_wg.copy()
    far[1, :3, 3] += [0.0, 2.0, 0.0]
    assert grasp_base_poses(layout, far) == []


def test_collision_checker_sees_the_gripper_in_the_shelf(arm):
    from imengine_core.trajectory.arm_collision import ArmCollisionChecker

    chk = ArmCollisionChecker(arm)
    assert not chk.collides(arm.robot.home)
    ik = arm_ik(arm, ArmIKSettings(collision=False))
    T_in = make_T(np.diag([1.0, -1.0, -1.0]), T_WA[:3, 3] + [0.0, 0.0, 0.09])  # TCP 3 cm inside the shelf top
    res = ik.solve(T_in, arm.robot.home)
    assert res.ok and chk.collides(res.q)
    assert chk.segment_collides(arm.robot.home, res.q)


def test_collision_checker_sees_the_object_at_rest_until_it_is_held(arm):
    from imengine_core.trajectory.arm_collision import ArmCollisionChecker

    chk = ArmCollisionChecker(arm)
    ik = arm_ik(arm, ArmIKSettings(collision=False))
    T_in = make_T(np.diag([1.0, -1.0, -1.0]), T_START[:3, 3] + [0.0, 0.0, 0.05])  # palm in the box's top
    res = ik.solve(T_in, arm.robot.home)
    assert res.ok and not chk.collides(res.q)  # the object is ignored without a rest pose
    chk.rest_object(T_START)
    assert chk.collides(res.q)
    assert not chk.collides(arm.robot.home)
    assert not chk.collides(res.q, T_og=np.linalg.inv(T_START) @ T_in)  # held: it moves with the gripper


def test_ik_moves_only_the_arm(arm):
    # The collision limit must be met by the arm joints: the fingers (and objects) stay where they are.
    ik = arm_ik(arm)
    set_opening(ik, arm, 0.05)
    T = make_T(np.diag([1.0, -1.0, -1.0]), T_WA[:3, 3] + [0.0, 0.0, 0.14])
    ik.solve(T, arm.robot.home)
    q = ik.config.q
    others = ~np.isin(np.arange(len(q)), arm.qadr)
    assert np.allclose(q[others], ik.q_full[others])


def test_replanning_the_place_keeps_the_pick_and_uses_the_in_hand_pose(arm):
    cands = sample_grasps(arm.scene.layout.objects[1].asset, T_START, T_GOAL, arm.scene.layout.objects[0].asset, T_WA)
    g = cands[0]
    ins = vertical_insertion(T_GOAL)
    plan = plan_pick_and_place(arm, T_START, ins, g.T_og, g.width)
    assert plan.ok, plan.reason
    # The object sits 3 mm off and 2 deg turned in the hand compared with the planned grasp.
    T_meas = g.T_og @ make_T(rot_z(np.radians(2.0)), [0.003, -0.002, 0.0])
    again = plan_pick_and_place(arm, T_START, ins, g.T_og, g.width, T_og_place=T_meas, pick_from=plan)
    assert again.ok, again.reason
    k = int(np.flatnonzero(plan.phase <= PHASES.index("lift"))[-1])
    np.testing.assert_array_equal(again.q[:k + 1], plan.q[:k + 1])
    np.testing.assert_array_equal(again.phase[:k + 1], plan.phase[:k + 1])
    # At the release the TCP is where the measured grasp puts the object at its goal.
    T_rel = again.T_wg[again.release_index]
    dp, dr = pose_error_rotvec(T_rel, T_GOAL @ T_meas)
    assert dp <= PlanSettings().insert_pos_tol and dr <= PlanSettings().insert_rot_tol_deg
    assert pose_error_rotvec(plan.T_wg[plan.release_index], T_GOAL @ T_meas)[0] > 0.002


def _weld_sag(arm, solref, seconds=0.5):
    """Drift [m] of the object held 12 cm out from link7 by the grasp weld while the arm holds still."""
    import mujoco

    from imengine_core.geometry.se3 import inv_T
    from imengine_core.trajectory.replay import _set_weld

    m = arm.model
    saved = m.eq_solref[arm.weld].copy()
    m.eq_solref[arm.weld] = solref
    try:
        d = mujoco.MjData(m)
        set_arm(arm, d, arm.robot.home, arm.robot.gripper_open)
        b7 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "robot/link7")
        bid = arm.scene.body_id("target")
        T7 = make_T(d.xmat[b7].reshape(3, 3), d.xpos[b7])
        qadr = m.jnt_qposadr[m.body_jntadr[bid]]
        d.qpos[qadr:qadr + 3] = (T7 @ make_T(t=[0.12, 0.0, 0.2]))[:3, 3]  # clear of the gripper
        d.qpos[qadr + 3:qadr + 7] = [1.0, 0.0, 0.0, 0.0]
        mujoco.mj_forward(m, d)

        def rel():
            return inv_T(make_T(d.xmat[b7].reshape(3, 3), d.xpos[b7])) @ make_T(d.xmat[bid].reshape(3, 3), d.xpos[bid])

        _set_weld(arm, d, bid)
        T0 = rel()
        while d.time < seconds:
            mujoco.mj_step(m, d)
        return pose_error_rotvec(rel(), T0)[0]
    finally:
        m.eq_solref[arm.weld] = saved


def test_grasp_weld_holds_the_object_firmly(arm):
    from imengine_core.trajectory.arm_scene import WELD_SOLREF

    np.testing.assert_allclose(arm.model.eq_solref[arm.weld], WELD_SOLREF)
    # Under its own weight the 100 g box sags 0.37 mm on MuJoCo's default weld, 20 times less on the grasp weld.
    assert _weld_sag(arm, [0.02, 1.0]) > 0.0002
    assert _weld_sag(arm, WELD_SOLREF) < 0.00005


def test_start_posture_turns_the_home_posture_out_of_an_obstacle(arm, cache_dir):
    from imengine_core.trajectory.arm_collision import ArmCollisionChecker, start_posture

    assert np.array_equal(start_posture(arm, T_START), arm.robot.home)  # nothing in the way: home itself
    d = arm.scene.data
    set_arm(arm, d, arm.robot.home)
    p_home = arm.tcp_pose(d)[:3, 3]
    # The shelf's top around the home TCP: the home posture starts inside it.
    layout = make_layout(cache_dir)
    blocked = SceneLayout([SceneObject("anchor", layout.objects[0].asset, make_T(t=p_home - [0, 0, 0.11]), fixed=True),
                           layout.objects[1]])
    arm2 = build_arm_scene(blocked, arm.robot, arm.T_wb)
    chk = ArmCollisionChecker(arm2)
    chk.rest_object(T_START)
    assert chk.collides(arm2.robot.home)
    q = start_posture(arm2, T_START)
    assert q is not None and not chk.collides(q)
    assert abs(q[0] - arm2.robot.home[0]) > 0.1
    np.testing.assert_allclose(q[1:], arm2.robot.home[1:])
    assert start_posture(arm2, T_START, yaws_deg=(0.0,)) is None
