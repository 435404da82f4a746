"""Replay in MuJoCo: the xArm7 carries a box onto a test shelf and it ends at the goal."""

import numpy as np
import pytest

from imengine_core.robots.xarm7 import fallback_xarm7
from imengine_core.trajectory.arm_plan import PHASES
from imengine_core.trajectory.arm_scene import build_arm_scene
from imengine_core.trajectory.grasp_pose import best_grasp
from imengine_core.trajectory.pick_and_place import plan_pick_and_place
from imengine_core.trajectory.replay import ReplaySettings, replay
from imengine_core.trajectory.timing import time_parameterize
from tests.trajectory.test_arm import (
    T_GOAL,
    T_START,
    T_WA,
    make_layout,
    vertical_insertion,
)


@pytest.fixture(scope="module")
def planned(cache_dir):
    robot = fallback_xarm7()
    arm = build_arm_scene(make_layout(cache_dir), robot)
    objs = arm.scene.layout.objects
    g = best_grasp(objs[1].asset, T_START, T_GOAL, objs[0].asset, T_WA)
    plan = plan_pick_and_place(arm, T_START, vertical_insertion(T_GOAL), g.T_og, g.width)
    assert plan.ok, plan.reason
    hold = np.isin(plan.phase, [PHASES.index("close"), PHASES.index("release")])
    traj = time_parameterize(plan.q, robot.velocity_limit * 0.5, robot.acceleration_limit * 0.5, robot.jerk_limit,
                             dt=0.02, dwell=np.where(hold, 0.6, 0.0))
    return arm, plan, traj


@pytest.mark.parametrize("attach", ["weld", "friction"])
def test_replay_puts_the_box_on_the_shelf(planned, attach):
    arm, plan, traj = planned
    res = replay(arm, traj, plan.gripper, plan.grasp_index, plan.release_index, T_GOAL, T_START,
                 settings=ReplaySettings(attach=attach))
    assert res.ok, res.reason
    assert res.final_pos_err <= 0.01 and res.final_rot_err_deg <= 5.0
    # It really was carried: lifted above the shelf top while held, and left the start.
    assert res.object_pose[:, 2].max() > T_GOAL[2, 3] + 0.05
    assert np.linalg.norm(res.object_pose[-1, :3] - T_START[:3, 3]) > 0.2
    # The arm tracked its commands.
    assert np.abs(res.q - res.action[:, :7]).max() < 0.1
    assert len(res.t) == len(traj.t) and res.ee_pose.shape == (len(traj.t), 7)
    print(f"{attach}: replay {res.wall_seconds:.2f} s wall for {traj.duration:.1f} s simulated, "
          f"final error {res.final_pos_err * 1e3:.1f} mm / {res.final_rot_err_deg:.2f} deg")


def test_a_plan_that_never_closes_the_gripper_fails(planned):
    arm, plan, traj = planned
    open_all = np.full_like(plan.gripper, arm.robot.gripper_open)
    res = replay(arm, traj, open_all, plan.grasp_index, plan.release_index, T_GOAL, T_START,
                 settings=ReplaySettings(attach="friction"))
    assert not res.ok and "from the goal" in res.reason


def test_replay_becomes_an_episode(planned, tmp_path):
    from imengine_core.dataset.episodes import (
        episode_from_replay,
        read_episodes,
        write_episode,
    )

    arm, plan, traj = planned
    res = replay(arm, traj, plan.gripper, plan.grasp_index, plan.release_index, T_GOAL, T_START)
    write_episode(tmp_path / "dataset.zarr", episode_from_replay("arm_test", res))
    st = read_episodes(tmp_path / "dataset.zarr")
    assert st.episode_ends.tolist() == [len(traj.t)]
    np.testing.assert_allclose(st.episode("arm_test").data["object_pose"], res.object_pose)


def test_weld_holds_the_object_where_it_was_grasped(planned):
    # Engaging the weld must not move the object: it keeps its pose relative to link7.
    import mujoco

    from imengine_core.geometry.se3 import inv_T, make_T
    from imengine_core.trajectory.arm_scene import set_arm
    from imengine_core.trajectory.replay import _set_weld

    arm, plan, _ = planned
    m = arm.model
    d = mujoco.MjData(m)
    set_arm(arm, d, plan.q[plan.grasp_index], arm.robot.gripper_open)
    bid = arm.scene.body_id("target")
    link7 = m.eq_obj1id[arm.weld]

    def rel():
        T_w7 = make_T(d.xmat[link7].reshape(3, 3), d.xpos[link7])
        return inv_T(T_w7) @ make_T(d.xmat[bid].reshape(3, 3), d.xpos[bid])

    # An asymmetric relative pose (a top-down grasp's is its own inverse), clear of the fingers.
    from imengine_core.geometry.se3 import quat_wxyz_from_R, rot_x, rot_z
    T_l7 = make_T(d.xmat[link7].reshape(3, 3), d.xpos[link7])
    T_obj = T_l7 @ make_T(rot_z(0.5) @ rot_x(0.3), [0.03, -0.02, 0.3])
    qadr = m.jnt_qposadr[m.body_jntadr[bid]]
    d.qpos[qadr:qadr + 3] = T_obj[:3, 3]
    d.qpos[qadr + 3:qadr + 7] = quat_wxyz_from_R(T_obj[:3, :3])
    mujoco.mj_forward(m, d)
    T0 = rel()
    _set_weld(arm, d, bid)
    for _ in range(200):
        mujoco.mj_step(m, d)
    T1 = rel()
    assert np.linalg.norm(T1[:3, 3] - T0[:3, 3]) < 2e-3
    assert np.degrees(np.arccos(np.clip((np.trace(T0[:3, :3].T @ T1[:3, :3]) - 1) / 2, -1, 1))) < 2.0


def test_velocity_feed_forward_tracks_the_trajectory_closer(planned):
    arm, plan, traj = planned
    errs = {}
    for ff in (True, False):
        res = replay(arm, traj, plan.gripper, plan.grasp_index, plan.release_index, T_GOAL, T_START,
                     settings=ReplaySettings(feed_forward=ff))
        errs[ff] = np.abs(res.q - traj.q).max()  # measured vs planned joints at the same samples [rad]
    assert errs[True] < 0.5 * errs[False], errs


def test_the_weld_needs_both_fingers_on_the_object(planned):
    arm, plan, traj = planned
    open_all = np.full_like(plan.gripper, arm.robot.gripper_open)
    res = replay(arm, traj, open_all, plan.grasp_index, plan.release_index, T_GOAL, T_START,
                 settings=ReplaySettings(attach="weld"))
    assert not res.ok and not res.grasped and "did not both touch" in res.reason
    # The box was never attached: it is still at its start.
    assert np.linalg.norm(res.object_pose[-1, :3] - T_START[:3, 3]) < 0.01
