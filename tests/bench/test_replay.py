"""The 3-D replay page (forceqp.bench.replay): the arm's geometry, the page's content, and the page
in a real browser (headless Chromium, the Debian package ``chromium``; .ci/run installs it).

The browser test keeps its screenshot under the test's tmp dir (``replay.png``) and copies it
to ``$FORCEQP_REPLAY_SHOT`` when that variable names a file.
"""

from __future__ import annotations

import html.parser
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import forceqp
from forceqp import cli
from forceqp.scenario.build import robot_model, true_params
from forceqp.bench.replay import ReplayError, arm_points, scenario_of_run, scene_data, write_replay
from forceqp.robots.iiwa_dh import build_model
from forceqp.scenario import load_scenario

#: the browser: $FORCEQP_CHROMIUM, else `chromium` on PATH (Debian's /usr/bin/chromium)
CHROMIUM = os.environ.get("FORCEQP_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
#: The true D1, D3, D5, D7 of the shipped scenarios' arm (circle.toml, NOTES.md).
TRUE_LENGTHS = [0.36, 0.42, 0.40, 0.26]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A 1.2 s `forceqp run circle` folder (trace.csv, summary.csv, meta.json, cell.json)."""
    out = tmp_path_factory.mktemp("run") / "circle-reference"
    assert cli.main(["run", "circle", "--solver", "reference", "--duration", "1.2", "--no-figures",
                     "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def page(run_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("page") / "replay.html"
    assert cli.main(["replay", str(run_dir), "--out", str(out)]) == 0
    return out


def test_arm_points_follow_the_traced_tool_and_the_true_link_lengths(run_dir):
    import pandas as pd

    trace = pd.read_csv(run_dir / "trace.csv")
    sc = load_scenario("circle")
    robot = robot_model(sc)
    rows = np.arange(0, len(trace), 37)
    thetas = trace[[f"theta_{i}" for i in range(1, 8)]].to_numpy()[rows]
    pts, links = arm_points(robot, true_params(sc), thetas)
    # the last point is the tool: the plant recorded its position in the trace
    np.testing.assert_allclose(pts[:, -1], trace[["x", "y", "z"]].to_numpy()[rows], atol=1e-9)
    # the non-zero segments along the chain are the true D-H offsets, in order
    for k in range(len(rows)):
        lengths = [np.linalg.norm(pts[k, j] - pts[k, i]) for i, j in links]
        np.testing.assert_allclose([v for v in lengths if v > 1e-9], TRUE_LENGTHS, atol=1e-12)
    # every link hangs from an earlier point (a tree drawn from the base)
    assert all(0 <= i < j for i, j in links) and links[-1][1] == pts.shape[1] - 1


class _UnitLengthIiwa:
    """A robot model whose Pinocchio `model` disagrees with its own tool position."""

    def __init__(self, robot):
        self._robot = robot
        self.model = build_model(np.ones(4))
        self.name, self.n = robot.name, robot.n

    def update(self, theta):
        self._robot.update(theta)

    def position_at(self, params, out=None):
        return self._robot.position_at(params, out)


def test_a_model_that_misses_the_tool_is_refused():
    sc = load_scenario("circle")
    fake = _UnitLengthIiwa(robot_model(sc))
    assert isinstance(fake.model, pin.Model)
    with pytest.raises(ReplayError, match="tool position"):
        arm_points(fake, true_params(sc), np.array([sc.robot.theta0]))


def test_scene_is_decimated_to_the_replay_rate():
    trace = forceqp.simulate("fixed-point-pjmi-neg", solver="reference", duration=1.0)
    data = scene_data(trace, load_scenario("fixed-point-pjmi-neg"), fps=50)
    assert data["frames"] == 51  # rows 0, 20, ..., 980 and the last row 999
    assert data["duration"] == pytest.approx(0.999)
    assert data["points"] == 9  # base, 7 joints, tool
    # a run that diverged after row 500: the replay stops at the last finite row
    broken = trace.copy()
    broken.loc[501:, ["theta_3", "x"]] = np.nan
    data = scene_data(broken, load_scenario("fixed-point-pjmi-neg"), fps=50)
    assert data["frames"] == 26 and data["duration"] == pytest.approx(0.5)  # rows 0, 20, ..., 500
    with pytest.raises(ReplayError, match="no trace row"):
        scene_data(broken.iloc[501:], load_scenario("fixed-point-pjmi-neg"))


class _Tags(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_page_is_self_contained(page):
    text = page.read_text(encoding="utf-8")
    parser = _Tags()
    parser.feed(text)
    scripts = [a for t, a in parser.tags if t == "script"]
    assert len(scripts) >= 3 and all("src" not in a for a in scripts)
    assert not [t for t, a in parser.tags if t in ("link", "img", "iframe", "object", "embed")]
    assert "MeshCat" in text and "replay-data" in text
    assert page.stat().st_size < 2_000_000


def test_unknown_run_dir_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["replay", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("forceqp: error:") and "no such run folder" in err
    (tmp_path / "empty").mkdir()
    assert cli.main(["replay", str(tmp_path / "empty")]) == 2
    assert "no trace.csv" in capsys.readouterr().err


def test_the_scenario_of_a_run_folder(run_dir, tmp_path):
    assert scenario_of_run(run_dir) == "circle"  # cell.json's key
    (tmp_path / "meta.json").write_text('{"command": "forceqp run \'my file.toml\' --solver osqp --out d"}')
    assert scenario_of_run(tmp_path) == "my file.toml"
    (tmp_path / "meta.json").write_text('{"command": "forceqp bench --out d"}')
    with pytest.raises(ReplayError, match="pass --scenario"):
        scenario_of_run(tmp_path)


def test_write_replay_from_a_simulate_trace(tmp_path):
    trace = forceqp.simulate("fixed-point-pjmi-neg", solver="reference", duration=0.3)
    out = write_replay(trace, tmp_path / "sub" / "p.html")
    assert out.is_file() and '"scenario":"fixed-point-pjmi-neg"' in out.read_text(encoding="utf-8")


# --------------------------------------------------------------------------------------
# in a real browser

#: Software WebGL (no GPU on CI machines), no network (every host name fails to resolve).
BROWSER_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--host-resolver-rules=MAP * ~NOTFOUND", "--disable-background-networking",
                 "--no-first-run", "--disable-extensions", "--enable-logging=stderr", "--v=0",
                 "--window-size=1000,700", "--virtual-time-budget=4000"]


def _chromium(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    assert Path(CHROMIUM).is_file(), "headless Chromium is missing: apt-get install -y chromium"
    profile = tmp_path / "profile"
    return subprocess.run([CHROMIUM, *BROWSER_FLAGS, f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)


def _console_errors(stderr: str) -> list[str]:
    """The page's console messages in Chromium's log, minus the GPU driver's own notices."""
    return [line for line in stderr.splitlines()
            if ":CONSOLE" in line and "GL Driver Message" not in line]


def test_page_loads_without_errors_and_shows_the_arm(page, tmp_path):
    url = page.resolve().as_uri() + "#t=0.9&paused"
    dom = _chromium(tmp_path, "--dump-dom", url)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert 'id="status" data-ready="1"' in dom.stdout, "the replay script did not finish"
    assert 'data-frames="61"' in dom.stdout
    assert '<pre id="errors"></pre>' in dom.stdout, "the page recorded errors"
    assert _console_errors(dom.stderr) == []

    shot = tmp_path / "replay.png"
    res = _chromium(tmp_path, f"--screenshot={shot}", url)
    assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
    assert _console_errors(res.stderr) == []
    keep = os.environ.get("FORCEQP_REPLAY_SHOT")
    if keep:
        shutil.copyfile(shot, keep)

    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[:2] == (700, 1000)
    assert img.std() > 20 and len(np.unique(img.reshape(-1, 3), axis=0)) > 500
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    # the arm's links (orange 0xf08a24 under the lights) and the force arrow (cyan 0x4ad7ff)
    orange = (r > 150) & (g > 60) & (g < 170) & (b < 90) & (r - b > 110)
    # (the sky gradient has b - g >= 44, the grey plane g - r ~ 20, the green axis b < 100)
    cyan = (g - r > 60) & (b - g < 35) & (b > 150) & (g > 150)
    assert orange.sum() > 2000, f"{orange.sum()} orange pixels: no arm in the 3-D view"
    assert cyan.sum() > 30, f"{cyan.sum()} cyan pixels: no force arrow"


#: Appended to a copy of the page: draws every frame and writes the force arrow's drawn length
#: (shaft + head, m), visibility and position into <pre id="arrow-probe">.
ARROW_PROBE = """<script>
(function () {
  var R = window.forceqpReplay, head = null, res = [];
  R.viewer.scene.traverse(function (o) {
    if (o.isMesh && o.material && o.material.color && o.material.color.getHex() === 0x4ad7ff) head = o;
  });
  var arrow = head.parent;
  for (var k = 0; k < R.frames; k++) {
    R.show(k);
    var len = 0;
    arrow.children.forEach(function (m) { len += m.scale.y; });
    res.push([arrow.visible ? len : 0, arrow.position.x, arrow.position.y, arrow.position.z]);
  }
  var out = document.createElement("pre");
  out.id = "arrow-probe";
  out.textContent = JSON.stringify(res);
  document.body.appendChild(out);
})();
</script>
"""


def _f32(b64: str) -> np.ndarray:
    import base64

    return np.frombuffer(base64.b64decode(b64), dtype="<f4").astype(float)


def test_force_arrow_scale(run_dir, page, tmp_path):
    """The arrow's length is |F| · 0.12 m / max|F_d| (the module docstring: the run's largest
    desired force ↦ 12 cm), drawn at the tool: in the page's data and as the browser draws it."""
    import pandas as pd

    trace = pd.read_csv(run_dir / "trace.csv")
    data = scene_data(trace, load_scenario("circle"))
    assert trace["force_d_n"].abs().max() == 20.0
    assert data["arrow_m_per_n"] == pytest.approx(0.12 / 20.0, rel=1e-12)
    text = page.read_text(encoding="utf-8")
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("</body>", ARROW_PROBE + "</body>"), encoding="utf-8")
    dom = _chromium(tmp_path, "--dump-dom", probe.resolve().as_uri() + "#paused")
    m = re.search(r'<pre id="arrow-probe">(.*?)</pre>', dom.stdout, re.S)
    assert m, dom.stderr[-2000:]
    drawn = np.array(json.loads(m.group(1)))
    force = _f32(data["force"])
    assert len(drawn) == data["frames"] == len(force)
    assert force.max() > 15.0  # the run pressed: the arrow is drawn long on some frames
    expected = np.abs(force) * 0.12 / 20.0
    expected[expected <= 1e-4] = 0.0  # shorter than 0.1 mm: hidden
    np.testing.assert_allclose(drawn[:, 0], expected, rtol=1e-5, atol=1e-7)
    # drawn from the tool (the last arm point), in the page's scene frame
    tool = _f32(data["arm"]).reshape(data["frames"], data["points"], 3)[:, -1]
    on = expected > 0
    np.testing.assert_allclose(drawn[on, 1:], tool[on], atol=1e-6)


# -- URDF arms (issue #11) -------------------------------------------------------------------


@pytest.mark.parametrize("name", ["iiwa14-circle", "panda-circle", "ur5e-circle"])
def test_urdf_arm_is_drawn_with_its_base_pose_tool_offset_and_parameters(name):
    """The drawing model follows the robot model's x(θ, p) for a moved and turned base, the
    scenario's tool offset and parameters off by a centimetre (the robot model's own kernel is
    the oracle; the drawing is Pinocchio's forward kinematics of an edited copy)."""
    import dataclasses

    from forceqp.scenario.build import params_estimate
    from forceqp.robots.urdf import rpy_matrix

    sc = load_scenario(name)
    base_p, base_rpy = np.array([0.3, -0.2, 0.1]), np.array([0.2, -0.1, 0.7])
    sc = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, base_position=base_p, base_rpy=base_rpy))
    robot = robot_model(sc)
    p_hat = params_estimate(sc)
    assert np.abs(p_hat - true_params(sc)).max() > 5e-3
    rng = np.random.default_rng(4)
    thetas = sc.robot.theta0 + rng.uniform(-0.5, 0.5, (5, robot.n))
    pts, links = arm_points(robot, p_hat, thetas)
    for k in range(len(thetas)):
        robot.update(thetas[k])
        np.testing.assert_allclose(pts[k, -1], robot.position_at(p_hat), atol=1e-12)
    # the first joint hangs from the moved base: its origin is b + R_b t̂_1 at every θ, t̂_1 the
    # URDF's placement with the estimated components (those expressed in the root frame, 0)
    ch = robot.chain
    t1 = np.array(robot.model.jointPlacements[1].translation)
    for k in np.nonzero((ch.param_frame == 0) & (ch.param_comp >= 0))[0]:
        t1[ch.param_comp[k]] = p_hat[k]
    np.testing.assert_allclose(pts[:, 1], np.broadcast_to(base_p + rpy_matrix(base_rpy) @ t1, (5, 3)), atol=1e-12)
    assert pts.shape[1] == robot.n + 2 and links[-1] == (robot.n, robot.n + 1)


def test_urdf_run_replays_end_to_end(tmp_path):
    out = tmp_path / "ur5e"
    assert cli.main(["run", "ur5e-circle", "--solver", "reference", "--duration", "0.3", "--no-figures",
                     "--replay", "--out", str(out)]) == 0
    html = (out / "replay.html").read_text(encoding="utf-8")
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', html, re.S)
    page_data = json.loads(m.group(1))
    assert (page_data["scenario"], page_data["solver"], page_data["robot"]) == ("ur5e-circle", "reference", "ur5e")
    import pandas as pd

    data = scene_data(pd.read_csv(out / "trace.csv"), load_scenario("ur5e-circle"), solver="reference")
    assert data["points"] == 8  # base, 6 joints, tool
    assert page_data == json.loads(json.dumps(data))  # the page holds the run's scene
