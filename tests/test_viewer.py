"""`m4c view`: the page renders in headless Chromium, moves with its slider, and shows measures
that agree with plain Pinocchio and coal on the exported URDF."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
from matplotlib.image import imread

from eval.cli import main
from eval.viewer import page as view
from toolkit import JOINT_NAMES, export_urdf
from toolkit.model import GRIPPER_CLEARANCE_M

# one worker builds the module's fixtures (the page and its screenshots), once
pytestmark = pytest.mark.xdist_group("viewer")

CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--virtual-time-budget=15000",
    "--window-size=800,600",
    "--enable-logging=stderr",
    "--v=0",
    "--host-resolver-rules=MAP * ~NOTFOUND",  # no network: the page must not need it
)
BACKGROUND = np.array(view._BACKGROUND_RGB) / 255.0


def _chromium() -> str:
    for name in ("chromium", "chromium-browser"):
        found = shutil.which(name)
        if found:
            return found
    pytest.fail(
        "Chromium is missing: the viewer test needs it (Debian: `apt-get install -y chromium`, "
        "as .ci/run does)"
    )


def _data(html: Path) -> dict:
    """The JSON the page carries."""
    text = html.read_text(encoding="utf-8")
    start = text.index('<script type="application/json" id="m4c-data">')
    body = text[text.index(">", start) + 1 : text.index("</script>", start)]
    return json.loads(body)


@pytest.fixture(scope="module")
def page(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A short supine plan (seed 1) and its page, both written by the command line."""
    d = tmp_path_factory.mktemp("view")
    plan, html = d / "plan.json", d / "plan.html"
    assert main(["plan", "--scene", "supine", "--seed", "1", "--json", "-o", str(plan)]) == 0
    assert main(["view", str(plan), "-o", str(html)]) == 0
    return plan, html


@pytest.fixture(scope="module")
def screenshots(page: tuple[Path, Path]) -> tuple[list[np.ndarray], list[str], int]:
    """Screenshots at the first and the last slider position (two Chromiums at once)."""
    _, html = page
    last = len(_data(html)["times_s"]) - 1
    chromium = _chromium()
    runs = []
    for k in (0, last):
        png = html.with_name(f"frame{k}.png")
        cmd = [chromium, *CHROMIUM_FLAGS, f"--screenshot={png}", f"{html.as_uri()}#frame={k}&hud=0"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        runs.append((png, proc))
    images, logs = [], []
    for png, proc in runs:
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            for _, p in runs:
                p.kill()
            pytest.fail(f"Chromium did not finish a screenshot of {html} in 120 s")
        assert png.exists(), f"Chromium wrote no screenshot (exit {proc.returncode}): {err[-2000:]}"
        images.append(imread(str(png))[..., :3])
        logs.append(err)
    return images, logs, last


def test_page_renders_and_moves_with_the_slider(screenshots) -> None:
    images, logs, last = screenshots
    for k, log in zip((0, last), logs, strict=True):
        # the page's script ran to its end at the frame asked for, without an error
        assert f"m4c-view ready: frame {k} of {last + 1}" in log, log[-2000:]
        assert f"s, frame {k}/{last}" in log  # the label counts as #frame=K does, from 0
        assert "Uncaught" not in log, log[-2000:]
    drawn = [float((np.abs(im - BACKGROUND).max(axis=-1) > 0.12).mean()) for im in images]
    # the floor grid alone covers about 3 % of an empty scene's pixels; robot, arm, body and
    # bed about 45 %
    assert min(drawn) > 0.2, drawn
    changed = float((np.abs(images[0] - images[1]).max(axis=-1) > 0.12).mean())
    assert changed > 0.005, changed  # the robot and the arm moved between the two frames


def test_page_is_self_contained_and_small(page) -> None:
    _, html = page
    text = html.read_text(encoding="utf-8")
    assert "<script src" not in text and "<link" not in text and "@import" not in text
    assert html.stat().st_size < 10e6
    data = _data(html)
    # six robot links, the gripper and two arm capsules move; the robot's base, the bed, torso,
    # head and pedestal stay
    assert len(data["moving"]) == 9
    assert sum(p.startswith("/m4c/robot/") for p in data["moving"]) == 7
    assert len(data["commands"]) == 2 * (9 + 5)


def test_panel_measures_agree_with_plain_pinocchio(page, tmp_path: Path, supine) -> None:
    """Contact residual, ROM margins and the clearance of the named pair, recomputed from the
    exported URDF alone."""
    plan, html = page
    states = np.array(json.loads(plan.read_text())["path"])
    metrics = _data(html)["metrics"]
    assert len(metrics["contact_pos_m"]) == len(states)
    urdf = export_urdf(supine.scene, tmp_path / "system.urdf")
    model = pin.buildModelFromUrdf(str(urdf))
    geom = pin.buildGeomFromUrdf(model, str(urdf), pin.COLLISION)
    data, gdata = model.createData(), pin.GeometryData(geom)
    idx = [model.joints[model.getJointId(n)].idx_q for n in JOINT_NAMES]
    fr, fh = model.getFrameId("grasp_robot"), model.getFrameId("grasp_human")
    obstacles = {o.name for o in supine.scene.obstacles}
    for k in range(0, len(states), 7):
        q = np.zeros(model.nq)
        q[idx] = states[k]
        pin.framesForwardKinematics(model, data, q)
        err = pin.log6(data.oMf[fr].inverse() * data.oMf[fh])
        assert metrics["contact_pos_m"][k] == pytest.approx(np.linalg.norm(err.linear), 1e-3, 1e-9)
        assert metrics["contact_rot_rad"][k] == pytest.approx(
            np.linalg.norm(err.angular), 1e-3, 1e-9
        )
        lo, hi = model.lowerPositionLimit[idx[6:]], model.upperPositionLimit[idx[6:]]
        margin = np.minimum(states[k, 6:] - lo, hi - states[k, 6:])
        np.testing.assert_allclose(metrics["rom_margin_rad"][k], margin, rtol=1e-3, atol=1e-6)
        # the named pair's distance, from the URDF's own shapes (the arm's capsules there are a
        # cylinder and two spheres)
        pin.updateGeometryPlacements(model, data, geom, gdata, q)
        links = [
            f"obstacle_{n}" if n in obstacles else n
            for n in metrics["clearance_pair"][k].split("--")
        ]
        objs = [
            [
                i
                for i, o in enumerate(geom.geometryObjects)
                if model.frames[o.parentFrame].name == link
            ]
            for link in links
        ]
        best = np.inf
        for a in objs[0]:
            for b in objs[1]:
                Ta, Tb = gdata.oMg[a], gdata.oMg[b]
                d = coal.distance(
                    geom.geometryObjects[a].geometry,
                    coal.Transform3s(Ta.rotation, Ta.translation),
                    geom.geometryObjects[b].geometry,
                    coal.Transform3s(Tb.rotation, Tb.translation),
                    coal.DistanceRequest(),
                    coal.DistanceResult(),
                )
                best = min(best, d)
        assert metrics["clearance_m"][k] == pytest.approx(best, rel=2e-3, abs=1e-5), links


def test_times_and_long_motions(tmp_path: Path, supine, monkeypatch) -> None:
    """A timed motion keeps its times; a long one is sampled evenly, its last state kept."""
    x = supine.rest_state()
    states = np.repeat(x[None], 25, axis=0)
    states[:, 0] += 1e-3 * np.arange(25)  # the robot turns away: each state has its own residual
    times = np.linspace(0.0, 3.0, 25) ** 2
    monkeypatch.setattr(view, "MAX_FRAMES", 10)
    html = view.write_view(supine, states, tmp_path / "v.html", times_s=times, title="t<1>")
    data = _data(html)
    keep = np.round(np.linspace(0, 24, 10)).astype(int)
    assert keep[-1] == 24
    np.testing.assert_allclose(data["times_s"], times[keep], atol=1e-6)
    # the frames shown are those states, the last one included (their residuals, from the model)
    residual = [supine.constraint.error(states[k]).pos_m for k in keep]
    np.testing.assert_allclose(data["metrics"]["contact_pos_m"], residual, rtol=1e-3, atol=1e-9)
    assert data["timing"] == "real timing; 10 of 25 samples"
    assert "<title>t&lt;1></title>" in html.read_text(encoding="utf-8")
    html = view.write_view(supine, states[:3], tmp_path / "w.html", rate_hz=4.0)
    assert _data(html)["times_s"] == [0.0, 0.25, 0.5]


def test_plan_trajectory_and_execution_files_are_told_apart(tmp_path: Path, supine) -> None:
    x = supine.rest_state().tolist()
    plan = {"scene": "supine", "path": [x, x], "joint_names": list(JOINT_NAMES)}
    (tmp_path / "p.json").write_text(json.dumps(plan))
    m = view.load_motion(tmp_path / "p.json")
    assert (m.kind, m.times_s, m.states.shape, m.scene) == ("path", None, (2, 10), "supine")
    plan["trajectory"] = {"times_s": [0.0, 0.5, 1.0], "positions": [x, x, x]}
    (tmp_path / "t.json").write_text(json.dumps(plan))
    m = view.load_motion(tmp_path / "t.json")
    assert m.kind == "trajectory" and m.times_s.tolist() == [0.0, 0.5, 1.0]
    execution = {"scene": "seated", "executed_states": [x] * 4, "executed_times_s": [0, 1, 2, 3]}
    (tmp_path / "e.json").write_text(json.dumps(execution))
    m = view.load_motion(tmp_path / "e.json")
    assert (m.kind, m.scene, m.states.shape) == ("execution", "seated", (4, 10))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ('{"path": [[0.1, 0.2', "is not JSON: truncated or garbled JSON"),
        ("PK\x03\x04 not a plan", "is not JSON: a zip archive"),
        ("", "is not JSON: an empty file"),
        ("[1, 2]", "holds no JSON object"),
        ('{"success": true}', "is neither a plan"),
        ('{"success": false, "reason": "time limit", "path": []}', "empty path"),
        ('{"path": [[1, 2, 3]]}', "shape (1, 3)"),
        ('{"executed_states": [[0,0,0,0,0,0,0,0,0,0]]}', "no executed_times_s"),
        ('{"executed_states": [], "executed_times_s": []}', "executed_states is empty"),
        ('{"path": [[0,0,0,0,0,0,0,0,0,0]], "joint_names": 3}', "joint_names 3 are not"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path: Path, capsys, content: str, message: str) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    assert main(["view", str(bad), "-o", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"m4c: error: {bad}: ") and message in err and "\n" not in err, err
    assert not (tmp_path / "x.html").exists()


def test_missing_output_directory_fails_before_the_work(tmp_path: Path, capsys, page) -> None:
    plan, _ = page
    assert main(["view", str(plan), "-o", str(tmp_path / "no" / "x.html")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_import_is_light() -> None:
    code = "import sys, eval.viewer.page; print(sorted({'meshcat', 'torch'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_rendered_scene_matches_the_model(supine) -> None:
    """The drawn shapes sit where the model puts them: the gripper's end at the grasp."""
    drawing = view._drawing(supine)
    x = supine.rest_state()
    poses = dict(zip((d.path for d in drawing.items), drawing.poses(x), strict=True))
    cyl = next(p for n, p in poses.items() if n.startswith("robot/robot_gripper"))
    grasp = supine.model.transform_grasp_robot_to_world(x)
    # the drawn cylinder's axis (meshcat's y, turned onto z) is the tool's approach axis
    np.testing.assert_allclose(cyl[:3, 1], grasp.rotation[:, 2], atol=1e-9)
    # and its end is the gripper's, which reaches the grasp on the forearm's axis
    r, length = supine.scene.human.forearm_radius_m, supine.scene.robot.gripper_length_m
    half = 0.5 * (length - r - GRIPPER_CLEARANCE_M)
    end = cyl[:3, 3] + (length - half) * cyl[:3, 1]
    np.testing.assert_allclose(end, grasp.translation, atol=1e-9)
