import numpy as np
import pytest

import imengine_core  # noqa: F401
from imengine_core.assets.registry import build_asset
from imengine_core.edit.prompts import grasp_prompt
from imengine_core.evaluation.hoi_metrics import hoi_metrics
from imengine_core.perception.grasp import perceive_grasp
from imengine_core.perception.hand_refine import ObjectSDF
from imengine_core.perception.segmentation import change_mask, mask_iou
from imengine_core.sealed.grasp_record import read_grasp_record
from imengine_core.sim.layout import resting_pose
from imengine_core.sim.render import SceneRenderer
from imengine_core.sim.scene import SceneLayout, SceneObject, Table, build_spec, compile_scene
from imengine_core.sim.view import ViewSettings, objects_aabb, select_view
from imengine_core.simulated.depth import SimulatedDepth
from imengine_core.simulated.grasp_editor import SimulatedGraspEditor
from imengine_core.simulated.grasp_fit import MAX_PENETRATION
from imengine_core.simulated.hand import SimulatedHandEstimator

# Category → (finger, region its pad must touch) of the paper's grasp descriptions.
FUNCTIONAL_PADS = {
    "power_drill": [("index", "trigger"), ("middle", "handle")],
    "trigger_sprayer": [("index", "trigger"), ("middle", "neck_grip")],
    "spray_bottle": [("index", "pump_button"), ("thumb", "body"), ("middle", "body")],
    "wine_glass": [("thumb", "stem"), ("index", "stem"), ("middle", "stem")],
    "paper_cup": [("thumb", "body"), ("index", "body"), ("middle", "body"), ("ring", "body"), ("pinky", "body")],
}


def test_required_pads_are_the_paper_descriptions():
    from imengine_core.simulated.grasp_fit import GRASP_SPECS

    for category, pads in FUNCTIONAL_PADS.items():
        required = {(t.finger, t.region) for t in GRASP_SPECS[category].targets if t.required}
        assert required == set(pads), category


@pytest.mark.parametrize("category", [
    pytest.param("power_drill", marks=pytest.mark.slow),
    pytest.param("trigger_sprayer", marks=pytest.mark.slow),
    pytest.param("spray_bottle", marks=pytest.mark.slow),
    "wine_glass",
    pytest.param("paper_cup", marks=pytest.mark.slow),
])
def test_fit_grasp_meets_its_acceptance_criterion(cache_dir, category):
    """The fit is accepted: at most MAX_PENETRATION deep, each required pad on its region (the
    paper's description), from the first seed as from another."""
    from imengine_core.assets import hand as H
    from imengine_core.simulated.grasp_editor import contacts
    from imengine_core.simulated.grasp_fit import fit_grasp, fit_sdf

    asset = build_asset(category, None, cache_dir=cache_dir)
    sdf = fit_sdf(asset, category)
    for seed in (0, 1):
        fit = fit_grasp(asset, category, np.random.default_rng(seed), approach_o=np.array([1.0, 0.0, 0.0]), sdf=sdf)
        touched = contacts(asset, H.HandModel(fit.theta, fit.T_oh).pose)
        print(category, seed, f"starts {fit.starts}, accepted {fit.accepted}, "
              f"penetration {fit.penetration * 1e3:.2f} mm", touched)
        assert fit.ok and fit.accepted >= 1
        assert fit.penetration <= MAX_PENETRATION
        for finger, region in FUNCTIONAL_PADS[category]:
            assert region in touched[finger], (finger, region, touched)


def _fake_fit(ok: bool, cost: float, penetration: float = 0.0):
    from imengine_core.simulated.grasp_fit import GraspFit

    err = 0.0 if ok else 0.01
    return GraspFit(np.zeros(20), np.eye(4), penetration, {"index": err}, cost, required=("index",))


def test_fit_grasp_keeps_the_best_accepted_start(cache_dir, monkeypatch):
    """Starts run until ``keep`` are accepted; the accepted one of least cost wins over any
    rejected start, however cheap; with none accepted, the least penetrating."""
    from imengine_core.simulated import grasp_fit as G

    asset = build_asset("wine_glass", None, cache_dir=cache_dir)
    landings = iter([_fake_fit(False, 0.1), _fake_fit(True, 5.0), _fake_fit(False, 0.2), _fake_fit(True, 3.0),
                     _fake_fit(True, 1.0)])
    monkeypatch.setattr(G, "_fit_from_start", lambda *a, **k: next(landings))
    fit = G.fit_grasp(asset, "wine_glass", np.random.default_rng(0), sdf=object(), starts=8, keep=2)
    assert (fit.ok, fit.cost, fit.starts, fit.accepted) == (True, 3.0, 4, 2)

    landings = iter([_fake_fit(False, 0.1, 0.004), _fake_fit(False, 9.0, 0.001), _fake_fit(False, 0.5, 0.003)])
    monkeypatch.setattr(G, "_fit_from_start", lambda *a, **k: next(landings))
    fit = G.fit_grasp(asset, "wine_glass", np.random.default_rng(0), sdf=object(), starts=3, keep=2)
    assert (fit.ok, fit.penetration, fit.starts, fit.accepted) == (False, 0.001, 3, 0)


def test_fit_grasp_starts_do_not_depend_on_earlier_landings(cache_dir, monkeypatch):
    """Start k draws from the k-th spawned child of the caller's generator, whatever ran before."""
    from imengine_core.simulated import grasp_fit as G

    asset = build_asset("wine_glass", None, cache_dir=cache_dir)
    draws = []

    def record(spec, ann, sdf, approach_o, gap, rng):
        draws.append((gap, rng.random()))
        return _fake_fit(False, 1.0)

    monkeypatch.setattr(G, "_fit_from_start", record)
    G.fit_grasp(asset, "wine_glass", np.random.default_rng(7), sdf=object(), starts=4)
    expected = [r.random() for r in np.random.default_rng(7).spawn(4)]
    assert [d for _, d in draws] == expected
    gaps = G.GRASP_SPECS["wine_glass"].standoffs
    assert [g for g, _ in draws] == [gaps[k % len(gaps)] for k in range(4)]


@pytest.fixture(scope="module")
def drill_edit(cache_dir, tmp_path_factory):
    """A drill grasp edit at the pipeline's default view (1200x896), where the hand covers ~8000 px:
    at 480x360 its 1-px boundary band alone is a fifth of its ~1300 px."""
    asset = build_asset("power_drill", {}, cache_dir=cache_dir)
    layout = SceneLayout([SceneObject("object", asset, resting_pose(asset, np.radians(200.0), np.zeros(2)))],
                         table=Table())
    cam = select_view(objects_aabb(layout), ViewSettings())
    sim = compile_scene(layout, build_spec(layout))
    with SceneRenderer(sim) as r:
        s0 = r.render(cam)
    rec_dir = tmp_path_factory.mktemp("grasp_rec")
    ed = SimulatedGraspEditor(layout, "power_drill", rec_dir)
    edited = ed.edit(s0, grasp_prompt("power_drill"), np.random.default_rng(3))
    return asset, layout, s0, edited, rec_dir


@pytest.mark.slow
def test_grasp_editor_drill_index_on_trigger_without_penetration(drill_edit):
    asset, layout, s0, edited, rec_dir = drill_edit
    rec = read_grasp_record(rec_dir)
    assert "trigger" in rec.contacts["index"]
    assert any("handle" in rec.contacts[f] for f in ("middle", "ring", "pinky"))
    assert rec.penetration_m < MAX_PENETRATION
    assert rec.joints_w.shape == (21, 3)
    assert set(edited.sidecar) == {"depth"}


@pytest.mark.slow
def test_grasp_editor_hand_visible_in_image(drill_edit):
    asset, layout, s0, edited, rec_dir = drill_edit
    rec = read_grasp_record(rec_dir)
    assert rec.hand_mask.sum() > 500
    changed = change_mask(edited.image, s0.rgb)
    assert changed[rec.hand_mask].mean() > 0.6  # skin over similar-toned wood is missed in places


@pytest.mark.slow
def test_grasp_perception_hand_mask_and_grounding(drill_edit):
    asset, layout, s0, edited, rec_dir = drill_edit
    rec = read_grasp_record(rec_dir)
    T_wo = layout.objects[0].T_wo
    gp = perceive_grasp(edited.image, edited.sidecar, s0, asset, T_wo, SimulatedHandEstimator(rec_dir),
                        SimulatedDepth(), rng=np.random.default_rng(0))
    assert mask_iou(gp.hand_mask, rec.hand_mask) >= 0.8
    err = np.linalg.norm(gp.joints_w - rec.joints_w, axis=1)
    assert np.median(err) < 0.02  # the estimate started several cm off in depth
    m = hoi_metrics(gp.vertices_w, gp.model_w.capsules(), ObjectSDF(asset, T_wo))
    print("HOI", m.to_dict(), "median joint err [m]", float(np.median(err)))
    assert m.pdm_max_cm < 1.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_cup_fit_thumb_opposes_fingers(cache_dir, seed):
    """The drawn cup wrap passes the paper's cup rule itself: thumb and fingers on the body, the
    thumb's contact at least 90 deg about the cup axis from the fingers' mean contact."""
    from imengine_core.assets import hand as H
    from imengine_core.evaluation.functional import GraspContacts, functional_score
    from imengine_core.simulated.grasp_fit import fit_grasp

    asset = build_asset("paper_cup", {"bottom_radius": 0.03, "top_radius": 0.04, "height": 0.1}, cache_dir=cache_dir)
    fit = fit_grasp(asset, "paper_cup", np.random.default_rng(seed), approach_o=np.array([1.0, 0.0, 0.0]))
    assert fit.ok
    pads = H.fingertip_pads(H.HandModel(fit.theta, fit.T_oh).pose)
    c = GraspContacts(points_o=pads, finger=np.arange(5), is_tip=np.ones(5, bool), lifted=True)
    res = functional_score("paper_cup", c, asset.annotations)
    assert fit.penetration <= MAX_PENETRATION
    assert res.details["thumb_angle_deg"] >= 90.0, res
    assert res.functional and res.details["wrap"], res


@pytest.mark.slow
def test_spray_bottle_fit_wraps_the_upper_body(cache_dir):
    """The drawn spray-bottle grasp holds the bottle: accepted (the index pad on the pump button,
    middle and thumb on the body, non-penetrating), the middle pad above the body centre, and the
    ring finger, which supports the grasp without being required, on the body below the collar.
    A pad on a region (a box) may still be some millimetres off the round body's surface: the
    acceptance criterion does not bound ``surface_gaps``."""
    from imengine_core.assets import hand as H
    from imengine_core.assets.grasp.spray_bottle import PARTS
    from imengine_core.simulated.grasp_fit import CONTACT_TOL, fit_grasp

    asset = build_asset("spray_bottle", None, cache_dir=cache_dir)
    sdf = ObjectSDF(asset, np.eye(4))
    fit = fit_grasp(asset, "spray_bottle", np.random.default_rng(0), approach_o=np.array([1.0, 0.0, 0.0]), sdf=sdf)
    assert fit.ok
    pads = H.fingertip_pads(H.HandModel(fit.theta, fit.T_oh).pose)
    ann = asset.annotations
    collar_bottom = asset.visual[PARTS.index("collar")].mesh.bounds[0, 2]
    print("surface gaps [mm]", {f: round(g * 1e3, 1) for f, g in fit.surface_gaps.items()}, "pad z", pads[:, 2])
    assert fit.penetration <= MAX_PENETRATION
    assert ann.regions["pump_button"].distance(pads[1])[0] <= CONTACT_TOL
    assert ann.regions["body"].distance(pads[2])[0] <= CONTACT_TOL
    assert pads[2][2] > ann.points["body_center"][2]
    assert ann.regions["body"].distance(pads[3])[0] <= 2 * CONTACT_TOL
    assert pads[3][2] < collar_bottom  # the ring finger wraps the body below the collar
    assert set(fit.surface_gaps) == {"index", "middle", "ring", "thumb"}
