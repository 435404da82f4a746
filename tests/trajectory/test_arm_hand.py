import dataclasses

import mujoco
import numpy as np
import pytest

import imengine_core
import imengine_core.assets.grasp  # noqa: F401  (registers the grasp objects)
from imengine_core.assets.registry import build_asset
from imengine_core.dataset.episodes import EpisodeError
from imengine_core.dataset.grasp_episodes import (
    arm_hand_episode,
    read_arm_hand_episodes,
    write_arm_hand_episodes,
)
from imengine_core.errors import ImEngineError
from imengine_core.geometry.se3 import make_T, pose_error_rotvec
from imengine_core.physics.grasp_sim import GraspSimulator
from imengine_core.physics.grasp_types import GraspSearchConfig, GraspTarget
from imengine_core.physics.pregrasp import initial_mean
from imengine_core.robots.retarget import TIP_IDX, HandKeypoints, retarget
from imengine_core.robots.shadow_hand import load_shadow_hand
from imengine_core.robots.xarm7 import load_xarm7
from imengine_core.trajectory.arm_hand import plan_arm_hand_grasp
from imengine_core.trajectory.arm_hand_plan import PHASES, HandGrasp, standoff_pose
from imengine_core.trajectory.arm_hand_scene import ARM_HAND_HOME, T_FLANGE_ROOT, build_arm_hand_scene
from imengine_core.trajectory.arm_hand_settings import ArmHandSettings
from imengine_core.trajectory.base_placement import candidate_bases


def side_grasp(hand, c_w, r, gap=0.005):
    """Palm facing -x at ``gap`` from a cylinder of radius ``r`` around ``c_w``, fingers along +y, thumb opposed."""
    y, z = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    R = np.stack([np.cross(y, z), y, z], 1)
    T = make_T(R, c_w - R @ np.array([0.011, -(0.011 + r + gap), 0.11]))
    q = np.zeros(hand.nq)
    q[hand.finger_joints.index("robot0:THJ4")] = 0.5
    q[hand.finger_joints.index("robot0:THJ3")] = 0.6
    return T, hand.couple(q)


@pytest.fixture(scope="module")
def setup(cache_dir):
    """A power grasp of the spray bottle that lifts with the floating hand, and its arm-hand rollout."""
    hand, robot = load_shadow_hand(), load_xarm7()
    asset = build_asset("spray_bottle", None, cache_dir)
    sim = GraspSimulator(hand, asset)
    T, q = side_grasp(hand, np.array([0, 0, 0.09]), 0.033)
    J = hand.keypoints_w(T, q)
    tgt = GraspTarget(retarget(hand, HandKeypoints(J)), J[TIP_IDX])
    cfg = GraspSearchConfig(dq0=0.8)
    floating = sim.rollout(initial_mean(sim, tgt, cfg), tgt, cfg)
    res = plan_arm_hand_grasp(asset, sim.T_wo0, floating, robot=robot, hand=hand)
    return hand, robot, asset, sim.T_wo0, floating, res


def test_floating_grasp_that_lifts_also_lifts_on_the_arm(setup):
    *_, floating, res = setup
    assert floating.C and floating.L and floating.z_lift >= 0.15
    assert res.ok, res.attempts
    assert res.failed_step is None and res.reason == ""
    assert res.lift_height >= 0.15
    assert not res.disturbed and res.replay.disturbance_m < 0.005
    assert not res.replay.arm_object_contact
    # the fingers touch the object only once the arm is at the pre-grasp
    t_grasp = res.trajectory.waypoint_times[res.plan.grasp_index]
    assert res.replay.first_contact_s >= t_grasp - 0.05
    # the object goes up with the palm
    assert res.replay.object_pose[-1, 2] - res.replay.object_pose[0, 2] == pytest.approx(res.lift_height, abs=1e-3)


def test_hand_is_attached_at_the_flange_without_gripper_or_mocap(setup):
    hand, robot, asset, T_wo, _, res = setup
    sc = build_arm_hand_scene(asset, T_wo, res.T_wb, robot, hand)
    m, d = sc.model, sc.scene.data
    assert m.nmocap == 0
    names = [m.body(b).name for b in range(m.nbody)]
    assert not any(n.endswith(("left_finger", "right_finger")) for n in names)
    assert m.njnt == 7 + len(hand.joint_names) + 1  # arm, hand, the object's free joint
    flange = m.body("robot/link7").id
    T_wf = make_T(d.xmat[flange].reshape(3, 3), d.xpos[flange])
    dp, dr = pose_error_rotvec(sc.palm_pose(d), T_wf @ T_FLANGE_ROOT @ hand.T_root_r)
    assert dp < 1e-6 and dr < 1e-4
    # at home nothing of the robot touches the table or the object
    robot_geoms = set(sc.geoms["arm"] + sc.geoms["hand"])
    env = set(sc.geoms["table"] + sc.geoms["object"])
    for c in d.contact[:d.ncon]:
        assert not ({c.geom1, c.geom2} & robot_geoms and {c.geom1, c.geom2} & env)
    assert np.allclose(d.qpos[sc.arm_qadr], ARM_HAND_HOME)


def test_plan_goes_home_standoff_pregrasp_lift(setup):
    hand, robot, asset, T_wo, floating, res = setup
    st, plan = ArmHandSettings(), res.plan
    g = HandGrasp.from_rollout(floating)
    sc = build_arm_hand_scene(asset, T_wo, res.T_wb, robot, hand)
    d = mujoco.MjData(sc.model)
    phases = [PHASES[p] for p in plan.phase]
    assert phases[0] == "home" and phases[-1] == "lift" and phases.count("grasp") == 1
    assert phases.index("free") < phases.index("approach") < phases.index("grasp") < phases.index("lift")

    def palm(q):
        sc.set_state(d, q, g.q_pre, T_wo)
        return sc.palm_pose(d)

    dp, dr = pose_error_rotvec(palm(plan.q[plan.grasp_index]), g.T_wr)
    assert dp <= st.pos_tol and dr <= st.rot_tol_deg
    T_stand = palm(plan.q[phases.index("approach") - 1])
    app = res.approach
    assert app is not None and app.clear  # a plain side grasp of a bottle has a clear way in
    dp, _ = pose_error_rotvec(T_stand, standoff_pose(g.T_wr, app.standoff, app.direction))
    assert dp <= 2 * st.pos_tol
    assert np.linalg.norm(T_stand[:3, 3] - g.T_wr[:3, 3]) == pytest.approx(app.standoff, abs=3e-3)
    assert np.allclose(plan.q_approach, app.q_approach)
    top = palm(plan.q[-1])
    assert top[2, 3] - g.T_wr[2, 3] == pytest.approx(st.lift, abs=st.pos_tol)
    assert np.count_nonzero(plan.phase == PHASES.index("lift")) == st.lift_waypoints
    # no waypoint puts the arm or hand into the table, or the arm into the object
    table, obj, arm = set(sc.geoms["table"]), set(sc.geoms["object"]), set(sc.geoms["arm"])
    robot_g = arm | set(sc.geoms["hand"])
    for i, q in enumerate(plan.q):
        sc.set_state(d, q, g.q_post if PHASES[plan.phase[i]] == "lift" else plan.q_approach, T_wo)
        for c in d.contact[:d.ncon]:
            pair = {c.geom1, c.geom2}
            if (pair & robot_g and pair & table) or (pair & arm and pair & obj):
                assert c.dist > -1e-3, (i, PHASES[plan.phase[i]], c.dist)


def test_trajectory_respects_joint_and_ruckig_limits(setup):
    hand, robot, asset, T_wo, _, res = setup
    st, tr, plan = ArmHandSettings(), res.trajectory, res.plan
    sc = build_arm_hand_scene(asset, T_wo, res.T_wb, robot, hand)
    m = sc.model
    jids = [m.joint("robot/" + j).id for j in robot.arm_joints]
    lo, hi = m.jnt_range[jids, 0], m.jnt_range[jids, 1]
    for q in (plan.q, tr.q):
        assert np.all(q >= lo - 1e-6) and np.all(q <= hi + 1e-6)
    # measured: MuJoCo's joint limits are soft, a joint held at its limit sits a hair beyond it
    assert np.all(res.replay.q >= lo - 0.01) and np.all(res.replay.q <= hi + 0.01)
    assert np.all(np.abs(tr.qd) <= st.speed * robot.velocity_limit + 1e-6)
    assert np.all(np.abs(tr.qdd) <= st.speed * robot.acceleration_limit + 1e-6)
    # the trajectory passes through every IK waypoint, and rests at the pre-grasp while the hand closes
    assert len(tr.waypoint_times) == len(plan.q)
    for i, tw in enumerate(tr.waypoint_times):
        q_at = [np.interp(tw, tr.t, tr.q[:, j]) for j in range(7)]
        assert np.allclose(q_at, plan.q[i], atol=2e-3)
    dwell = st.preshape_s + st.close_s + st.hold_s
    at = (tr.t >= tr.waypoint_times[plan.grasp_index]) & (tr.t <= tr.waypoint_times[plan.grasp_index] + dwell)
    assert np.allclose(tr.q[at], plan.q[plan.grasp_index])
    # the servos track it: measured joints within 2 cm·rad of the command outside the close
    assert np.max(np.abs(res.replay.q - res.replay.action[:, :7])) < 0.05


def test_episode_arrays_have_consistent_lengths(setup, tmp_path):
    hand, *_, res = setup
    ep = arm_hand_episode("spray_bottle-arm", res.replay)
    T = len(res.trajectory.t)
    assert ep.length == T
    assert ep.data["hand_joint_pos"].shape == (T, hand.nq)
    assert ep.data["action"].shape == (T, 7 + len(hand.actuated_joints))
    assert ep.data["gripper"][0] == 0.0 and ep.data["gripper"][-1] == 1.0
    assert np.all(np.diff(ep.data["timestamp"]) > 0)
    write_arm_hand_episodes(tmp_path, [ep])
    short = dataclasses.replace(ep, data={k: v[:10] for k, v in ep.data.items()})
    store = write_arm_hand_episodes(tmp_path, [short])  # the same scene again replaces it
    assert store.scene_ids == ["spray_bottle-arm"] and list(store.episode_ends) == [10]
    assert np.array_equal(read_arm_hand_episodes(tmp_path).episode("spray_bottle-arm").data["joint_pos"],
                          ep.data["joint_pos"][:10])
    bad = dataclasses.replace(ep, data={**ep.data, "joint_pos": ep.data["joint_pos"][:-1]})
    with pytest.raises(EpisodeError, match="joint_pos"):
        write_arm_hand_episodes(tmp_path, [bad])


def test_approach_into_the_object_is_reported_as_disturbed(setup):
    hand, robot, asset, T_wo, floating, res = setup
    g = HandGrasp.from_rollout(floating)
    # The pre-grasp 3 cm further along the approach: the palm pushes the bottle on the way in.
    T_in = g.T_wr.copy()
    T_in[:3, 3] -= 0.03 * g.T_wr[:3, 1]
    grasp_in = HandGrasp(T_in, g.q_pre, g.q_post)
    # Without the kinematic path check the replay finds it ...
    st = ArmHandSettings(plan_approach=False, path_penetration_tol=np.inf)
    bad = plan_arm_hand_grasp(asset, T_wo, grasp_in, st, robot=robot, hand=hand, bases=[res.T_wb])
    assert not bad.ok and bad.failed_step == "disturbed"
    assert bad.disturbed and bad.replay.disturbance_m > 0.005
    assert "before the close" in bad.reason
    # ... with it, the plan is dropped before it is replayed.
    bad = plan_arm_hand_grasp(asset, T_wo, grasp_in, robot=robot, hand=hand, bases=[res.T_wb])
    assert not bad.ok and bad.failed_step == "ik" and bad.replay is None
    assert "into the object" in bad.reason


def test_bad_grasp_and_bases(setup):
    hand, robot, asset, T_wo, floating, _ = setup
    with pytest.raises(ImEngineError, match="q_pre"):
        plan_arm_hand_grasp(asset, T_wo, HandGrasp(np.eye(4), np.zeros(3), np.zeros(3)), robot=robot, hand=hand)
    g = HandGrasp.from_rollout(floating)
    bases = candidate_bases(g, T_FLANGE_ROOT @ hand.T_root_r, keep_out=T_wo[:3, 3])
    assert bases
    for T_wb in bases:
        assert np.linalg.norm(T_wb[:2, 3] - T_wo[:2, 3]) >= 0.15
        assert T_wb[2, 3] == 0.0
    none = plan_arm_hand_grasp(asset, T_wo, g, robot=robot, hand=hand, bases=[])
    assert not none.ok and none.failed_step == "bases" and none.replay is None
