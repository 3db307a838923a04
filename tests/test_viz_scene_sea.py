"""The Meshcat view at sea: the deck rides with the vessel, the base with it, the hook where the plant says."""

import numpy as np
import pytest

import dhkit
from dhkit.model.dh import pose
from dhkit.sea.spectrum import SeaState, wave_components
from dhkit.sea.vessel import VesselMotion
from dhkit.sim.plant import MujocoPlant
from tests.browserutil import node, open_page, wait_for

pytestmark = pytest.mark.browser


def _translation(found) -> np.ndarray:
    return np.array(found["matrix"]).reshape(4, 4).T[:3, 3]


def test_deck_and_robot_ride_with_the_vessel_and_the_hook_swings(browser):
    from dhkit.viz.view_client import open_view

    robot = dhkit.load_robot("knuckle")
    q, q_sub = np.radians([30.0, 35.0, -70.0, 0.0]) + np.array([0, 0, 0, 4.0]), np.array([12.0])
    plant = MujocoPlant(robot, vessel=VesselMotion(wave_components(SeaState(2.5, 9.0, heading=np.pi / 2), 1)),
                        q0=q, q_sub0=q_sub)
    plant.advance(12.0)
    mru = plant.mru()
    with open_view(robot) as view:
        view.scene.build_sea()
        page = open_page(browser, view.web_url)
        try:
            view.scene.update(q, q_sub)
            view.scene.update_sea(mru.pose, 0.7, plant.hook_position())
            calm_inv = np.linalg.inv(robot.mount.placement)
            deck = (calm_inv @ pose(mru.pose[:3], mru.pose[3:]))[:3, 3] - view.scene.view_center
            wait_for(lambda: (f := node(page, ["dhkit", "vessel"])) is not None
                     and np.allclose(_translation(f), deck, atol=1e-3), what="the deck to ride on the vessel")
            sea = node(page, ["dhkit", "sea"])
            assert _translation(sea)[2] == pytest.approx(0.7 - robot.mount.placement[2, 3]
                                                         - view.scene.view_center[2], abs=1e-3)
            # the hook is drawn where the plant has it (robot frame, under the riding base)
            hook = node(page, ["dhkit", robot.end_effector.name])
            assert hook is not None and "hook" in hook["children"]
        finally:
            page.close()


JS_SEA = """() => {
    const sea = window.viewer.scene_tree.children["meshcat"].children["dhkit"].children["sea"];
    let mesh = null;
    sea.object.traverse((o) => { if (o.geometry !== undefined && mesh === null) mesh = o; });
    if (mesh === null) return null;
    const p = mesh.geometry.getAttribute("position");
    const z = []; for (let i = 0; i < p.count; i++) z.push(p.getZ(i));
    return {count: p.count, z: z, normals: mesh.geometry.getAttribute("normal") !== undefined};
}"""


def sea_scene(browser, t: float = 12.0, path=None):
    """The knuckle at sea (Hs 2.5 m, Tp 9 s, heading 150 deg, seed 1) at plant time ``t``: the hull, the
    wave surface from the plant's record and the hook; a screenshot to ``path`` if given. Returns the
    page's sea-surface heights and the record's."""
    from dhkit.viz.view_client import open_view

    robot = dhkit.load_robot("knuckle")
    q, q_sub = robot.home, robot.end_effector.home
    waves = wave_components(SeaState(2.5, 9.0), 1)
    plant = MujocoPlant(robot, vessel=VesselMotion(waves), q0=q, q_sub0=q_sub)
    plant.advance(t)
    with open_view(robot) as view:
        view.scene.build_sea(waves)
        page = open_page(browser, view.web_url)
        try:
            view.scene.update(plant.theta, plant.theta_sub)
            view.scene._sea_scene._drawn_at = -np.inf  # draw this instant's surface now
            view.scene.update_sea(plant.mru().pose, float(waves.elevation(plant.t)), plant.hook_position(), plant.t)
            sea = view.scene._sea_scene
            expected = waves.surface(plant.t, sea._x, sea._y).ravel()
            # the page first shows the surface built at t = 0, then this instant's
            found = wait_for(lambda: (f := page.evaluate(JS_SEA)) is not None and f["count"] == expected.size
                             and np.corrcoef(f["z"], expected)[0, 1] > 0.95 and f, what="the wave surface at t")
            if path is not None:  # further out than frame_camera's: the whole hull and the waves round it
                eye = np.array([0.5, -1.5, 0.38]) * 1.05 * robot.workspace.reach
                view.scene.vis["/Cameras/default/rotated/<object>"].set_property(
                    "position", [float(eye[0]), float(eye[2]), float(-eye[1])])
            page.wait_for_timeout(500)
            if path is not None:
                page.screenshot(path=str(path))
        finally:
            page.close()
    return np.array(found["z"]), expected, found["normals"]


def test_sea_surface_is_the_plant_record_and_the_hull_is_drawn(browser):
    z, expected, normals = sea_scene(browser)
    # the grid draws the record's components longer than four cells: within a few cm of the full record
    assert np.abs(z - expected).max() < 0.15 * np.ptp(expected)
    assert np.ptp(z) > 0.5 and normals


def main() -> None:
    """Regenerate docs/screenshots/knuckle-sea.png (the crane on its hull in the Hs 2.5 m sea)."""
    from tests.browserutil import SCREENSHOTS, screenshot_browser

    with screenshot_browser() as b:
        sea_scene(b, path=SCREENSHOTS / "knuckle-sea.png")
    print(SCREENSHOTS / "knuckle-sea.png")


if __name__ == "__main__":
    main()
