"""Sharing a scene's search items with helper processes (``search_pool``)."""

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from imengine_core.errors import ImEngineError
from imengine_core.perception import search_pool as sp


class _Inputs:
    def __init__(self, offset: int):
        self.offset = offset

    def open(self):
        return _State(self.offset)


class _State:
    def __init__(self, offset: int):
        self.offset = offset

    def close(self) -> None:
        pass


def _square(st: _State, x: int):
    time.sleep(0.004)
    return x * x + st.offset, os.getpid()


def _fails_on_three(st: _State, x: int):
    if x == 3:
        raise ValueError(f"item {x}")
    return x


def _helper_dies(st: _State, x: int):
    if os.getpid() != st.offset:
        os._exit(3)  # the helper process ends abruptly, mid-map
    time.sleep(0.004)
    return x


@pytest.fixture(scope="module")
def pool():
    p = sp.SearchPool(2)
    yield p
    p.close()


def _wait_for_helper(pool: sp.SearchPool, state: _State, timeout: float = 60.0) -> None:
    # A helper takes items once it has imported and opened the scene; until then this process takes them all.
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if any(pid != os.getpid() for _, pid in pool.map(_square, list(range(40)), state)):
            return
    pytest.fail("the helper process never took an item")


def test_map_returns_serial_results_in_order_and_shares_the_items(pool):
    inputs = _Inputs(7)
    state = inputs.open()
    pool.bind(inputs)
    _wait_for_helper(pool, state)
    out = pool.map(_square, list(range(60)), state)
    assert [v for v, _ in out] == [x * x + 7 for x in range(60)]
    pids = {pid for _, pid in out}
    assert os.getpid() in pids and len(pids) == 2
    assert pool.map(_square, [], state) == []
    assert [v for v, _ in pool.map(_square, [5], state)] == [32]


def test_an_item_error_is_raised_here_with_its_type(pool):
    inputs = _Inputs(0)
    state = inputs.open()
    pool.bind(inputs)
    _wait_for_helper(pool, state)
    with pytest.raises(ValueError, match="item 3"):
        pool.map(_fails_on_three, list(range(40)), state)
    assert pool.map(_fails_on_three, [0, 1, 2], state) == [0, 1, 2]  # the pool goes on serving


def test_a_dying_helper_loses_no_item():
    p = sp.SearchPool(2)
    try:
        inputs = _Inputs(os.getpid())
        state = inputs.open()
        p.bind(inputs)
        t0 = time.monotonic()
        while p.alive and time.monotonic() - t0 < 60:
            out = p.map(_helper_dies, list(range(50)), state)
            assert out == list(range(50))
        assert not p.alive
        assert p.map(_helper_dies, list(range(10)), state) == list(range(10))  # alone from now on
    finally:
        p.close()


def test_default_processes_reads_the_environment(monkeypatch):
    monkeypatch.setenv(sp.ENV_PROCESSES, "3")
    assert sp.default_processes() == 3
    monkeypatch.setenv(sp.ENV_PROCESSES, "zero")
    with pytest.raises(ImEngineError, match=sp.ENV_PROCESSES):
        sp.default_processes()
    monkeypatch.delenv(sp.ENV_PROCESSES)
    assert 1 <= sp.default_processes() <= sp.MAX_PROCESSES
    assert sp.start_helpers(1) is None


def test_shared_cores_gives_each_scene_its_share_and_leaves_a_users_setting():
    from flows.settings import shared_cores

    env = {}
    with shared_cores(2, env) as v:
        assert v == env[sp.ENV_PROCESSES] == str(max(1, sp.available_cores() // 2))
    assert env == {}  # restored
    env = {sp.ENV_PROCESSES: "1"}
    with shared_cores(1, env) as v:
        assert v is None and env[sp.ENV_PROCESSES] == "1"
    assert env == {sp.ENV_PROCESSES: "1"}


def test_a_script_without_a_main_guard_runs_once(tmp_path: Path):
    # spawn imports the main module in a child again; the helpers must not run a script's top level.
    script = tmp_path / "job.py"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(Path(__file__).resolve().parents[2])!r})
        from imengine_core.perception import search_pool as sp
        from tests.perception.test_search_pool import _Inputs, _square
        print("top level", flush=True)
        with sp.scene_map(_Inputs(1), processes=2) as pmap:
            t0 = time.monotonic()
            while time.monotonic() - t0 < 60:
                out = pmap.map(_square, range(40))
                if len({{pid for _, pid in out}}) == 2:
                    break
        print("shared", len({{pid for _, pid in out}}) == 2, [v for v, _ in out][:3], flush=True)
    """))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("top level") == 1
    assert "shared True [1, 2, 5]" in r.stdout


def test_pose_does_not_depend_on_the_number_of_processes(goal_scene):
    from imengine_core.perception.pose import PoseConfig, estimate_pose

    g = goal_scene
    args = (g.goal.rgb, g.goal.mask("target"), g.goal.depth, g.camera, g.target)
    one = estimate_pose(*args, PoseConfig(processes=1), scene_depth=g.s0.depth, scene_rgb=g.s0.rgb)
    two = estimate_pose(*args, PoseConfig(processes=2), scene_depth=g.s0.depth, scene_rgb=g.s0.rgb)
    assert [h.provider for h in one.hypotheses] == [h.provider for h in two.hypotheses]
    for a, b in zip(one.hypotheses, two.hypotheses, strict=True):
        np.testing.assert_array_equal(a.T_wo, b.T_wo)
        assert a.score == b.score
