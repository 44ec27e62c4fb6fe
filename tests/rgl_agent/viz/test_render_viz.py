"""Rendering and visualisation: frames, overlays from explain(), value heatmaps,
relation-graph edge widths, videos and their optional dependencies, the CLI and the gallery
script. Untrained policies and short episodes keep this fast."""

from __future__ import annotations

import runpy
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("matplotlib")

from conftest import REPO

from crowdnav_env.kinematics import N_ACTIONS, N_HEADINGS, N_SPEEDS, heading_samples  # noqa: E402
from crowdnav_env.render import Scene, SceneRenderer, require_matplotlib  # noqa: E402
from rgl_agent import make_policy  # noqa: E402
from rgl_agent.viz import (  # noqa: E402
    Explanation,
    FrameRenderer,
    decision_values,
    draw_relation_graph,
    edge_widths,
    has_mp4_encoder,
    relation_edges,
    run_episode,
    save_video,
    value_heatmap,
)
from rgl_agent.viz.cli import main as render_main  # noqa: E402

ROOT = REPO
SIZE = 160


def _env():
    return gym.make("CrowdCircle-v0")


def _policy(env, name="mp-rgl-multistep", seed=0):
    u = env.unwrapped
    return make_policy(name, u.observation_space, u.action_space, config=u.config, seed=seed)


def _not_blank(img: np.ndarray) -> bool:
    return img.std() > 5 and len(np.unique(img.reshape(-1, 3), axis=0)) > 20


def _hand_scene(n_slots=4, real=(0, 1, 3)):
    pos = np.array([[1.0, 0.0], [0.0, 1.5], [-1.0, 0.5], [-2.0, -1.0]])[: n_slots]
    idx = np.array(real)
    return Scene(
        robot_position=np.array([[0.0, -3.0]]), robot_velocity=np.zeros((1, 2)), robot_radius=np.array([0.3]),
        robot_goal=np.array([[0.0, 4.0]]), robot_theta=np.array([np.pi / 2]), robot_active=np.array([True]),
        human_position=pos[idx], human_velocity=np.zeros((len(idx), 2)), human_radius=np.full(len(idx), 0.3),
        human_index=idx, time=0.0,
    )


def _axes(polar=False):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 3), dpi=50)
    FigureCanvasAgg(fig)
    return fig.add_subplot(1, 1, 1, projection="polar" if polar else None)


# ---------------------------------------------------------------------- frames
def test_env_frames_are_the_plain_scene():
    env = gym.make("CrowdCircle-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8 and _not_blank(frame)
    # the env's frame is exactly the scene drawn from its own state, nothing else
    again = SceneRenderer(env.unwrapped.config).draw_scene(Scene.from_sim(env.unwrapped.sim))
    np.testing.assert_array_equal(frame, again)
    # a scene built from the observation shows the same agents
    s_obs, s_sim = Scene.from_observation(obs), Scene.from_sim(env.unwrapped.sim)
    np.testing.assert_allclose(s_obs.human_position, s_sim.human_position, atol=1e-5)
    np.testing.assert_allclose(s_obs.robot_position, s_sim.robot_position, atol=1e-5)
    env.close()


@pytest.mark.parametrize("name", ["mp-rgl-multistep", "lm-sarl-linear"])
def test_overlay_frames_shape_and_not_blank(name):
    env = _env()
    policy = _policy(env, name)
    obs, info = env.reset(seed=5)
    scene = Scene.from_observation(obs, info["time"])
    exp = Explanation.from_explain(policy.explain(obs))
    r = FrameRenderer(env.unwrapped.config, size=SIZE)
    with_overlays = r.draw(scene, exp)
    plain = r.draw(scene, None)
    assert with_overlays.shape == plain.shape == r.frame_shape == (SIZE, 2 * SIZE, 3)
    assert with_overlays.dtype == np.uint8
    assert _not_blank(with_overlays[:, :SIZE]) and _not_blank(with_overlays[:, SIZE:])
    assert not np.array_equal(with_overlays[:, :SIZE], plain[:, :SIZE])  # the overlays are drawn
    if name == "lm-sarl-linear":
        assert exp.attention is not None and exp.relation is None
    else:
        assert exp.relation is not None and exp.predicted_humans.shape[0] == 2
    scene_only = FrameRenderer(env.unwrapped.config, size=SIZE, heatmap=False).draw(scene)
    assert scene_only.shape == (SIZE, SIZE, 3) and _not_blank(scene_only)


# ---------------------------------------------------------------------- heatmap
def test_heatmap_cells_are_the_policy_action_values():
    env = _env()
    policy = _policy(env, "mp-rgl-multistep")
    obs, info = env.reset(seed=7)
    out = policy.explain(obs)
    exp = Explanation.from_explain(out)
    r = FrameRenderer(env.unwrapped.config, size=SIZE)
    r.draw(Scene.from_observation(obs, info["time"]), exp)
    hm = r.last_heatmap
    values = out["action_values"][0]
    cells = np.ma.getdata(hm.mesh.get_array()).reshape(N_HEADINGS, N_SPEEDS)
    np.testing.assert_array_equal(cells, values[1:].reshape(N_HEADINGS, N_SPEEDS))
    np.testing.assert_array_equal(hm.grid.reshape(-1), values[1:])
    assert hm.stop_value == values[0]
    np.testing.assert_allclose(hm.stop.get_facecolor(), hm.cmap(hm.norm(values[0])))
    assert hm.chosen == int(out["action"][0])
    # the planned (d-step) values: exactly those, blank where the search did not expand
    rp = FrameRenderer(env.unwrapped.config, size=SIZE, values="planned")
    rp.draw(Scene.from_observation(obs), exp)
    planned = out["planned_values"][0]
    arr = rp.last_heatmap.mesh.get_array()
    assert np.array_equal(np.ma.getmaskarray(arr).reshape(-1), np.isnan(planned[1:]))
    finite = np.isfinite(planned[1:])
    np.testing.assert_array_equal(np.ma.getdata(arr).reshape(-1)[finite], planned[1:][finite])


def test_heatmap_geometry_heading_and_speed():
    values = np.arange(N_ACTIONS, dtype=np.float64)
    ax = _axes(polar=True)
    hm = value_heatmap(ax, values, chosen=1 + 4 * 5 + 4)
    coords = hm.mesh.get_coordinates()  # (17, 6, 2): theta, r corners
    centre_theta = 0.5 * (coords[:-1, :-1, 0] + coords[1:, :-1, 0])
    centre_r = 0.5 * (coords[:-1, :-1, 1] + coords[:-1, 1:, 1])
    np.testing.assert_allclose(centre_theta[:, 0], heading_samples("holonomic"))  # row h = heading h
    np.testing.assert_allclose(centre_r[0], np.arange(N_SPEEDS) + 1.5)  # column s = speed ring s
    t, rr = hm.marker.get_data()
    assert np.isclose(t[0], np.pi / 2) and np.isclose(rr[0], 1.5 + 4)  # 90 deg, full speed
    with pytest.raises(ValueError, match="81"):
        value_heatmap(ax, values[:80])


def test_decision_values_per_depth():
    env = _env()
    policy = _policy(env, "mp-rgl-multistep")
    obs, _ = env.reset(seed=2)
    v1, a1 = decision_values(policy, obs, 1)
    v2, _ = decision_values(policy, obs, 2)
    np.testing.assert_array_equal(v1, policy.explain(obs)["action_values"][0])
    assert a1 == int(np.argmax(v1))
    assert v2.shape == (N_ACTIONS,) and np.isfinite(v2).all()  # every cell of the d = 2 map is filled


# ---------------------------------------------------------------------- relation graph
def test_relation_edge_widths_follow_A():
    # robot + 4 slots, slot 2 is padding; rows need not be symmetric
    a = np.array([
        [0.10, 0.50, 0.15, 0.00, 0.25],
        [0.20, 0.20, 0.10, 0.00, 0.50],
        [0.20, 0.20, 0.20, 0.20, 0.20],
        [0.30, 0.30, 0.00, 0.10, 0.30],
        [0.05, 0.05, 0.00, 0.80, 0.10],
    ])
    scene = _hand_scene(real=(0, 1, 3))
    edges = relation_edges(a, scene.human_index)
    want = {(0, 1): 0.50, (0, 2): 0.15, (0, 4): 0.25,
            (1, 2): (0.10 + 0.20) / 2, (1, 4): (0.50 + 0.05) / 2, (2, 4): (0.20 + 0.00) / 2}
    assert {(i, j): s for i, j, s in edges} == pytest.approx(want)
    assert all(3 not in (i, j) for i, j, _ in edges)  # the padded slot has no edge
    lc, drawn = draw_relation_graph(_axes(), scene, a, max_width=10.0)
    widths = np.asarray(lc.get_linewidths())
    strengths = np.array([s for _, _, s, _ in drawn])
    np.testing.assert_allclose(widths, 10.0 * strengths)  # proportional to the strength
    order = np.argsort(strengths, kind="stable")
    assert np.all(np.diff(widths[order]) >= 0)  # monotone
    assert widths[[i for i, e in enumerate(drawn) if e[:2] == (0, 1)][0]] == widths.max()  # strongest = widest
    # a strictly increasing map, 0 -> 0
    s = np.linspace(0, 1, 11)
    assert edge_widths(s)[0] == 0 and np.all(np.diff(edge_widths(s)) > 0)
    # robot row only
    assert len(relation_edges(a, scene.human_index, human_pairs=False)) == 3


# ---------------------------------------------------------------------- optional dependencies
def test_missing_mp4_encoder_names_the_extra(tmp_path, monkeypatch):
    frames = [np.full((16, 16, 3), c, np.uint8) for c in (0, 128, 255)]
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import imageio_ffmpeg -> ImportError
    with pytest.raises(ImportError, match=r"pip install 'crowdnav-rgl\[video\]'"):
        save_video(frames, tmp_path / "x.mp4")
    assert not (tmp_path / "x.mp4").exists()
    with pytest.warns(UserWarning, match=r"crowdnav-rgl\[video\]"):
        written = save_video(frames, tmp_path / "x.mp4", gif_fallback=True)
    assert written == tmp_path / "x.gif" and written.stat().st_size > 0
    assert not has_mp4_encoder()


def test_missing_imageio_and_matplotlib_name_the_extra(tmp_path, monkeypatch):
    frames = [np.zeros((8, 8, 3), np.uint8)]
    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    with pytest.raises(ImportError, match=r"crowdnav-rgl\[render\]"):
        save_video(frames, tmp_path / "x.gif")
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(ImportError, match=r"crowdnav-rgl\[render\]"):
        require_matplotlib()


def test_cli_falls_back_to_gif_without_encoder(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    rc = render_main(["--method", "rgl-linear", "--untrained", "--seed", "1", "--max-steps", "2", "--size", "120",
                      "--out", str(tmp_path / "e.mp4")])
    err = capsys.readouterr().err
    assert rc == 0 and (tmp_path / "e.gif").exists() and not (tmp_path / "e.mp4").exists()
    assert "crowdnav-rgl[video]" in err


@pytest.mark.skipif(not has_mp4_encoder(), reason="imageio-ffmpeg not installed")
def test_mp4_round_trip(tmp_path):
    import imageio_ffmpeg

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (48, 64, 3), dtype=np.uint8) for _ in range(3)]
    path = save_video(frames, tmp_path / "x.mp4", fps=4)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert meta["size"] == (64, 48) and meta["fps"] == 4 and sum(1 for _ in reader) == 3


# ---------------------------------------------------------------------- the episode is unchanged
def test_rendering_and_explain_do_not_change_the_episode():
    cfg_env = _env()
    base = run_episode(cfg_env, _policy(cfg_env, "mp-rgl-multistep", seed=4), seed=11, explain=False, max_steps=6)
    env2 = gym.make("CrowdCircle-v0", render_mode="rgb_array")
    policy2 = _policy(env2, "mp-rgl-multistep", seed=4)
    ep = run_episode(env2, policy2, seed=11, explain=True, max_steps=6)
    r = FrameRenderer(env2.unwrapped.config, size=SIZE)
    for s, e in zip(ep.scenes, ep.explanations):
        r.draw(s, e)
        assert e is not None
    env2.render()
    np.testing.assert_array_equal(base.robot_positions, ep.robot_positions)
    np.testing.assert_array_equal(base.human_positions, ep.human_positions)
    assert base.rewards == ep.rewards and [int(a) for a in base.actions] == [int(a) for a in ep.actions]
    # the explanation describes the decision that was taken
    assert [e.action for e in ep.explanations] == [int(a) for a in ep.actions]
    # and the policy is still in the same state: a third run gives the same actions
    again = run_episode(env2, policy2, seed=11, explain=False, max_steps=6)
    np.testing.assert_array_equal(again.robot_positions, base.robot_positions)


# ---------------------------------------------------------------------- CLI and gallery
def test_cli_kinds(tmp_path):
    common = ["--method", "mp-rgl-onestep", "--untrained", "--seed", "3"]
    assert render_main(common + ["--kind", "trajectory", "--max-steps", "4", "--out", str(tmp_path / "t.png")]) == 0
    assert render_main(common + ["--max-steps", "2", "--size", "120", "--out", str(tmp_path / "e.gif")]) == 0
    assert render_main(common + ["--kind", "heatmap", "--step", "1", "--depths", "1", "2",
                                 "--out", str(tmp_path / "h.png")]) == 0
    import imageio.v2 as imageio

    for name in ("t.png", "h.png"):
        assert _not_blank(imageio.imread(tmp_path / name)[..., :3])
    gif = imageio.mimread(tmp_path / "e.gif")
    assert gif[0].shape[:2] == (120, 240)


def test_cli_missing_checkpoint_is_a_clear_error(tmp_path, monkeypatch, capsys):
    import rgl_agent

    def missing(name, seed=None, **kwargs):
        raise FileNotFoundError(f"no pretrained checkpoint for {name!r}")

    monkeypatch.setattr(rgl_agent, "load_pretrained", missing, raising=False)
    out = tmp_path / "e.gif"
    assert render_main(["--method", "mp-rgl-multistep", "--seed", "1017", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "mp-rgl-multistep" in err and "--untrained" in err and "--checkpoint" in err and not out.exists()
    assert len(err.strip().splitlines()) == 1


def test_cli_loads_a_checkpoint_file(tmp_path):
    env = _env()
    policy = _policy(env, "rgl-linear", seed=9)
    policy.save(tmp_path / "p.safetensors")
    out = tmp_path / "t.png"
    assert render_main(["--method", "rgl-linear", "--checkpoint", str(tmp_path / "p.safetensors"), "--seed", "2",
                        "--max-steps", "3", "--out", str(out)]) == 0 and out.exists()
    assert render_main(["--method", "mp-rgl-onestep", "--checkpoint", str(tmp_path / "p.safetensors"),
                        "--out", str(out)]) == 2  # a file of another method


def test_gallery_script_on_untrained_weights(tmp_path):
    script = runpy.run_path(str(ROOT / "examples" / "make_gallery.py"))
    rc = script["main"](["--untrained", "--out", str(tmp_path), "--seed", "5", "--max-steps", "3", "--size", "120"])
    assert rc == 0
    for name in ("mp_rgl_crossing.gif", "mp_rgl_trajectory.png", "value_heatmap_d1_vs_d2.png", "gallery.json"):
        assert (tmp_path / name).stat().st_size > 0


def test_heatmap_unicycle_headings_are_relative_to_the_robot():
    from crowdnav_env.kinematics import heading_samples as hs

    ax = _axes(polar=True)
    hm = value_heatmap(ax, np.linspace(0, 1, N_ACTIONS), chosen=0, kinematics="unicycle", robot_theta=1.0)
    coords = hm.mesh.get_coordinates()
    centre_theta = 0.5 * (coords[:-1, 0, 0] + coords[1:, 0, 0])
    np.testing.assert_allclose(centre_theta, 1.0 + hs("unicycle"))
    t, r = hm.marker.get_data()
    assert r[0] == 0.0  # the stop action is the centre disc


def test_trajectory_plot_labels_positions_every_few_steps(tmp_path):
    from rgl_agent.viz import plot_trajectory

    env = _env()
    ep = run_episode(env, _policy(env, "orca"), seed=4, max_steps=7)
    assert all(e is None for e in ep.explanations)  # ORCA explains nothing: scenes only
    fig = plot_trajectory(ep, env.unwrapped.config, every=3, path=tmp_path / "t.png")
    labels = [t.get_text() for t in fig.axes[0].texts]
    n = len(ep.scenes[0].human_index) + 1  # every human and the robot carry the time
    for t in (0, 3, 6, 7):  # every 3 steps and the last one
        assert labels.count(f"{ep.scenes[t].time:.1f}") == n
    assert (tmp_path / "t.png").stat().st_size > 0


def _shipped(name: str) -> bool:
    try:
        from rgl_agent.pretrained import available
    except ImportError:
        return False
    return bool(available().get(name))


@pytest.mark.skipif(not _shipped("mp-rgl-multistep"), reason="no shipped mp-rgl-multistep checkpoint")
def test_cli_uses_the_shipped_checkpoint(tmp_path):
    out = tmp_path / "h.png"
    assert render_main(["--method", "mp-rgl-multistep", "--seed", "1017", "--kind", "heatmap", "--depths", "1", "2",
                        "--out", str(out)]) == 0
    assert out.stat().st_size > 0
