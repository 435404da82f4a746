"""Robot loader: shipped fallback xArm7, Menagerie preferred when one is on disk."""

import shutil

import mujoco
import numpy as np
import pytest

from imengine_core.errors import AssetError
from imengine_core.robots.xarm7 import (
    FALLBACK_XML,
    check_robot,
    find_menagerie_xarm7,
    load_xarm7,
)


@pytest.fixture
def no_menagerie(monkeypatch, tmp_path):
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)
    monkeypatch.setenv("MENAGERIE_CACHE_DIR", str(tmp_path / "empty_cache"))


def test_falls_back_to_the_shipped_model(no_menagerie):
    r = load_xarm7()
    assert r.source == "fallback" and r.xml_path == FALLBACK_XML
    check_robot(r)
    m = r.spec().compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    # xArm7 zero pose: flange 206 mm in front of the base axis, 120.5 mm up; TCP 172 mm below it.
    tcp = d.site_xpos[m.site("link_tcp").id]
    np.testing.assert_allclose(tcp, [0.206, 0.0, 0.1205 - 0.172], atol=1e-6)
    assert r.stroke == pytest.approx(0.085)
    lo, hi = m.jnt_range[m.joint("joint4").id]
    assert lo == pytest.approx(np.radians(-11), abs=1e-3) and hi == pytest.approx(np.radians(225), abs=1e-3)


def _fake_menagerie(folder):
    d = folder / "ufactory_xarm7"
    d.mkdir(parents=True)
    shutil.copy(FALLBACK_XML, d / "xarm7.xml")
    return d / "xarm7.xml"


def test_menagerie_root_is_preferred(monkeypatch, tmp_path, no_menagerie):
    xml = _fake_menagerie(tmp_path / "menagerie")
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path / "menagerie"))
    r = load_xarm7()
    assert r.source == "menagerie" and r.xml_path == xml
    assert load_xarm7(prefer_menagerie=False).source == "fallback"


def test_menagerie_package_cache_needs_a_complete_marker(monkeypatch, tmp_path, no_menagerie):
    cache = tmp_path / "cache"
    monkeypatch.setenv("MENAGERIE_CACHE_DIR", str(cache))
    model = cache / "models" / "ufactory_xarm7-16cfe120310f44c0"
    model.mkdir(parents=True)
    shutil.copy(FALLBACK_XML, model / "xarm7.xml")
    assert find_menagerie_xarm7() is None  # half-published: ignored
    (model / ".complete").write_text("{}")
    assert find_menagerie_xarm7() == model / "xarm7.xml"


def test_a_menagerie_file_without_the_expected_names_is_rejected(monkeypatch, tmp_path, no_menagerie):
    d = tmp_path / "m" / "ufactory_xarm7"
    d.mkdir(parents=True)
    (d / "xarm7.xml").write_text("<mujoco><worldbody><body name='b'><joint name='joint1'/>"
                                 "<geom size='0.1'/></body></worldbody></mujoco>")
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path / "m"))
    with pytest.raises(AssetError, match="lacks"):
        load_xarm7()
