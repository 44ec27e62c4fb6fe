"""Training: a tiny run end to end with resume, IL beats random, the done mask of the TD
target, seeded runs, the shipped pretrained policies. Fast: tiny schedules only."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from crowdnav_env import CrowdNavConfig, benchmark_seeds
from crowdnav_env.gym_env import CrowdNavEnv
from rgl_agent import POLICY_NAMES, load_pretrained
from rgl_agent.pretrained import PRETRAINED_NAMES, SB3_NAMES, available
from rgl_agent.training import ReplayMemory, TrainConfig, Trainer, evaluate, td_targets
from rgl_agent.training.cli import main as cli_main
from rgl_agent.training.rollout import make_envs, run_episodes, summarize
from rgl_agent.training.trainer import RunFolderError

GAMMA = CrowdNavConfig().gamma_step


def tiny(method: str = "mp-rgl-onestep", **kw) -> TrainConfig:
    base = dict(method=method, seed=3, il_episodes=6, il_epochs=2, rl_episodes=4, train_batches=5, batch_size=20,
                val_episodes=4, val_interval=2, checkpoint_interval=2, target_update_interval=2, num_envs=2,
                epsilon_decay_episodes=4)
    base.update(kw)
    return TrainConfig(**base)


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def losses(path):
    return [(r["phase"], r["episode"], r["value_loss"], r["motion_loss"]) for r in rows(path)]


# --------------------------------------------------------------------------- TD target
def test_td_target_masks_terminal_transitions_known_answer():
    reward = torch.tensor([0.0, -0.01, 1.0, -0.25, 0.0])
    next_value = torch.tensor([0.5, 0.4, 0.9, 0.7, 0.3])
    done = torch.tensor([0.0, 0.0, 1.0, 1.0, 0.0])  # success and collision are terminal; the last is a timeout
    got = td_targets(reward, next_value, done, GAMMA)
    want = torch.tensor([GAMMA * 0.5, -0.01 + GAMMA * 0.4, 1.0, -0.25, GAMMA * 0.3])
    torch.testing.assert_close(got, want)


def test_terminal_transition_is_stored_with_its_reward_and_done_flag():
    env = make_envs(CrowdNavConfig(), 1)
    straight = 1 + 4 * 5 + 4  # full speed along +y
    ep = run_episodes(env, [benchmark_seeds("val")[0]], lambda slots, batch: [straight] * len(slots))[0]
    assert ep.event in ("success", "collision") and ep.terminated
    tr = ep.transitions(GAMMA)
    assert tr["reward"].shape[0] == ep.steps == tr["done"].shape[0]
    assert tr["done"][-1] == 1.0 and tr["done"][:-1].sum() == 0.0
    assert float(tr["reward"][-1]) in (1.0, -0.25)
    mem = ReplayMemory(1000, 5)
    idx = mem.push(tr)
    mem.next_value[idx] = 123.0  # whatever V_target says about the state after the end
    target = td_targets(mem.reward[idx], mem.next_value[idx], mem.done[idx], GAMMA)
    assert float(target[-1]) == float(tr["reward"][-1])  # no bootstrap after the terminal step
    assert torch.all(target[:-1] > 100.0)
    # the Monte-Carlo targets of IL: G_s = r_s + gamma G_{s+1}
    mc = tr["mc_value"]
    torch.testing.assert_close(mc[:-1], tr["reward"][:-1] + GAMMA * mc[1:])


@pytest.mark.parametrize("store_last", [True, False])
def test_store_last_transition_false_drops_every_episodes_last_step(tmp_path, store_last):
    """The ablation of RGL's bug: without the last transitions no stored row is terminal, and the
    memory holds steps - 1 rows per kept episode (IL and RL alike)."""
    cfg = tiny(method="rgl-linear", rl_episodes=2, il_epochs=1, val_episodes=0, store_last_transition=store_last)
    tr = Trainer(cfg, tmp_path / "run", progress=False)
    tr.learn()
    ep = [r for r in rows(tmp_path / "run" / "episodes.csv") if r["kept"] == "1"]
    steps = sum(int(r["steps"]) for r in ep)
    terminal = sum(r["event"] in ("success", "collision") for r in ep)
    m = tr.memory
    assert len(m) == (steps if store_last else steps - len(ep))
    assert float(m.done[: len(m)].sum()) == (terminal if store_last else 0)
    assert terminal > 0


@pytest.mark.parametrize("store_timeouts", [True, False])
def test_rl_store_timeouts_false_keeps_timeouts_out_of_the_memory(tmp_path, store_timeouts):
    """RGL's explorer stored only RL episodes that end in success or collision: with
    ``rl_store_timeouts=False`` a timed-out RL episode is logged with kept 0 and adds no row."""
    cfg = tiny(method="rgl-linear", rl_episodes=6, il_epochs=1, val_episodes=0, rl_store_timeouts=store_timeouts,
               env=CrowdNavConfig(time_limit=10.0))
    tr = Trainer(cfg, tmp_path / "run", progress=False)
    tr.learn()
    log = rows(tmp_path / "run" / "episodes.csv")
    rl = [r for r in log if r["phase"] == "rl"]
    timeouts = [r for r in rl if r["event"] == "timeout"]
    assert timeouts, "the setting needs at least one RL timeout"
    assert all(r["kept"] == ("1" if store_timeouts else "0") for r in timeouts)
    assert all(r["kept"] == "1" for r in rl if r["event"] != "timeout")
    assert len(tr.memory) == sum(int(r["steps"]) for r in log if r["kept"] == "1")


def test_dropping_the_last_transition_keeps_the_monte_carlo_targets_of_the_others():
    env = make_envs(CrowdNavConfig(), 1)
    straight = 1 + 4 * 5 + 4
    ep = run_episodes(env, [benchmark_seeds("val")[0]], lambda slots, batch: [straight] * len(slots))[0]
    full, cut = ep.transitions(GAMMA), ep.transitions(GAMMA, drop_last=True)
    assert set(cut) == set(full)
    for k in full:
        assert cut[k].shape[0] == ep.steps - 1
        torch.testing.assert_close(cut[k], full[k][:-1])
    assert float(cut["done"].sum()) == 0.0
    assert float(cut["mc_value"][-1]) == pytest.approx(float(full["reward"][-2] + GAMMA * full["mc_value"][-1]))


def test_memory_wraps_around_and_round_trips():
    mem = ReplayMemory(5, 2)
    for k in range(3):
        mem.push({"robot": torch.full((2, 9), float(k)), "humans": torch.zeros(2, 2, 5), "mask": torch.ones(2, 2),
                  "reward": torch.full((2,), float(k)), "done": torch.zeros(2), "next_robot": torch.zeros(2, 9),
                  "next_humans": torch.zeros(2, 2, 5), "next_mask": torch.ones(2, 2), "mc_value": torch.zeros(2)})
    assert len(mem) == 5 and mem.ptr == 1
    assert mem.reward.tolist() == [2.0, 0.0, 1.0, 1.0, 2.0]
    other = ReplayMemory(5, 2)
    other.load_state_dict(mem.state_dict())
    assert other.ptr == 1 and torch.equal(other.reward, mem.reward) and torch.equal(other.robot, mem.robot)


def test_epsilon_schedule():
    cfg = TrainConfig()
    assert cfg.epsilon(0) == 0.5 and cfg.epsilon(2000) == pytest.approx(0.3) and cfg.epsilon(4000) == pytest.approx(0.1)
    assert cfg.epsilon(9999) == pytest.approx(0.1)


def test_config_round_trips_and_validates(tmp_path):
    cfg = tiny(env=CrowdNavConfig(human_num=3))
    cfg.save(tmp_path / "c.json")
    assert TrainConfig.load(tmp_path / "c.json") == cfg
    with pytest.raises(ValueError, match="method"):
        TrainConfig(method="sarl")
    with pytest.raises(ValueError, match="num_envs"):
        TrainConfig(num_envs=0)


@pytest.mark.parametrize("method", ["mp-rgl-multistep", "rgl-linear"])
def test_graph_init_normal_redraws_only_the_relation_weights(method):
    """``graph_init="normal"`` (RGL's code: torch.randn) gives W_a and W(l) std 1 instead of
    Xavier's sqrt(2 / 64) = 0.177, leaves f_r, f_h and the heads as the default draws them, and
    the target network starts as a copy of the re-drawn value network."""
    def trainer(init):
        return Trainer(tiny(method, il_episodes=0, rl_episodes=0, num_envs=1, async_collection=False, graph_init=init),
                       progress=False)

    default, normal, again = trainer("xavier"), trainer("normal"), trainer("normal")
    def nets(t):
        return [n for n in (t.value_net, t.motion_net) if n is not None]
    assert len(nets(normal)) == (2 if method.startswith("mp-rgl") else 1)
    for d, n, a in zip(nets(default), nets(normal), nets(again)):
        for p in (d.graph.w_a, *d.graph.w):
            assert 0.15 < p.std().item() < 0.21
        for p in (n.graph.w_a, *n.graph.w):
            assert 0.9 < p.std().item() < 1.1
        assert torch.equal(n.graph.w_a, a.graph.w_a)  # seeded
        assert not torch.equal(n.graph.w[0], n.graph.w[1])
        redrawn = {"graph.w_a", "graph.w.0", "graph.w.1"}
        for (name, pd), (_, pn) in zip(d.named_parameters(), n.named_parameters()):
            assert torch.equal(pd, pn) == (name not in redrawn), name
    for k, v in normal.target_net.state_dict().items():
        assert torch.equal(v, normal.value_net.state_dict()[k])
    with pytest.raises(ValueError, match=r"graph_init must be one of \['xavier', 'normal'\], got 'kaiming'"):
        TrainConfig(graph_init="kaiming")


def test_robot_centric_value_frame_trains_end_to_end(tmp_path):
    """The f_V-input ablation runs end to end (on the fused update path) and its best checkpoint
    loads with the setting."""
    from rgl_agent.nets import RGLLinearValueNetwork
    from rgl_agent.policies import load_policy

    cfg = tiny("mp-rgl-multistep", value_frame="robot-centric")
    t = Trainer(cfg, tmp_path / "run", progress=False)
    assert t.fused is not None and isinstance(t.value_net, RGLLinearValueNetwork)
    t.learn()
    assert t.state["stage"] == "done"
    assert isinstance(load_policy(tmp_path / "run" / "best.safetensors").value_net, RGLLinearValueNetwork)
    with pytest.raises(ValueError, match="applies to the mp-rgl methods only"):
        TrainConfig(method="lm-sarl-linear", value_frame="robot-centric")


# --------------------------------------------------------------------------- a tiny run
def test_tiny_run_writes_checkpoint_and_resume_equals_uninterrupted(tmp_path):
    full = tiny(rl_episodes=6)
    Trainer(full, tmp_path / "full", progress=False).learn()

    part = tmp_path / "part"
    Trainer(tiny(rl_episodes=4), part, progress=False).learn()
    for f in ("config.json", "last.pt", "best.safetensors", "final.safetensors", "episodes.csv", "il.csv", "val.csv"):
        assert (part / f).is_file(), f
    assert json.loads((part / "config.json").read_text())["method"] == "mp-rgl-onestep"
    resumed = Trainer.load(part, progress=False, rl_episodes=6)
    assert resumed.state["stage"] == "done" and resumed.state["rl_episodes"] == 4  # restored, not restarted
    resumed.learn()
    assert resumed.state["rl_episodes"] == 6
    # same seed and settings: the interrupted + resumed run is the uninterrupted run
    assert losses(part / "episodes.csv") == losses(tmp_path / "full" / "episodes.csv")
    for a, b in zip(resumed.policy.state_dict().values(),
                    Trainer.load(tmp_path / "full", progress=False).policy.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    v = rows(part / "val.csv")
    assert [r["rl_episode"] for r in v] == ["0", "2", "4", "6"]
    # the shipped format: the best checkpoint loads as a policy that acts
    from rgl_agent import load_policy

    pol = load_policy(part / "best.safetensors")
    obs, _ = CrowdNavEnv().reset(seed=5)
    a, _ = pol.predict(obs, deterministic=True)
    assert 0 <= int(a) < 81


def test_resume_after_interruption_mid_rl(tmp_path):
    """A crash after a checkpoint: rows logged after it are dropped and the run resumes there."""
    out = tmp_path / "run"
    tr = Trainer(tiny(rl_episodes=2), out, progress=False)
    tr.learn()
    first = losses(out / "episodes.csv")
    # simulate a crash that logged an extra row after the last checkpoint
    with open(out / "episodes.csv", "a") as f:
        f.write("rl,2,1,0.5,timeout,120,0,0,1,9,9,0,0\n")
        f.write("rl,3,17")  # and a row cut short by a kill mid-write
    tr2 = Trainer(tiny(rl_episodes=4), out, progress=False)
    assert losses(out / "episodes.csv") == first
    tr2.learn()
    assert [r["episode"] for r in rows(out / "episodes.csv") if r["phase"] == "rl"] == ["0", "1", "2", "3"]


def test_other_settings_in_the_folder_need_overwrite(tmp_path):
    out = tmp_path / "run"
    Trainer(tiny(rl_episodes=0, il_epochs=1), out, progress=False)
    with pytest.raises(RunFolderError, match="overwrite"):
        Trainer(tiny(rl_episodes=0, il_epochs=1, seed=4), out, progress=False)
    Trainer(tiny(rl_episodes=0, il_epochs=1, seed=4), out, overwrite=True, progress=False)
    a_file = tmp_path / "notes.txt"
    a_file.write_text("not a run")
    for overwrite in (False, True):
        with pytest.raises(RunFolderError, match="notes.txt exists and is not a folder"):
            Trainer(tiny(rl_episodes=0, il_epochs=1), a_file, overwrite=overwrite, progress=False)
    assert a_file.read_text() == "not a run"


def test_two_runs_with_one_seed_give_the_same_first_losses(tmp_path):
    cfg = tiny(method="rgl-linear", rl_episodes=2, val_episodes=0)
    for name in ("a", "b"):
        Trainer(cfg, tmp_path / name, progress=False).learn()
    la, lb = losses(tmp_path / "a" / "episodes.csv"), losses(tmp_path / "b" / "episodes.csv")
    assert la == lb and any(r[2] for r in la)
    assert ([r["value_loss"] for r in rows(tmp_path / "a" / "il.csv")]
            == [r["value_loss"] for r in rows(tmp_path / "b" / "il.csv")])
    Trainer(cfg.replace(seed=4), tmp_path / "c", progress=False).learn()
    assert losses(tmp_path / "c" / "episodes.csv") != la


def test_cli_runs_without_prompts(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["--method", "rgl-linear", "--seed", "1", "--out", str(out), "--il-episodes", "2", "--il-epochs", "1",
            "--rl-episodes", "2", "--train-batches", "2", "--val-episodes", "2", "--num-envs", "2", "--no-progress"]
    assert cli_main(args) == 0
    assert (out / "final.safetensors").is_file()
    assert cli_main(args[:3] + ["2"] + args[4:]) == 2  # another seed in the same folder: refused, no prompt
    assert "overwrite" in capsys.readouterr().err
    assert cli_main(args[:3] + ["2"] + args[4:] + ["--overwrite"]) == 0


# --------------------------------------------------------------------------- learning
def test_imitation_learning_beats_a_random_policy():
    cfg = TrainConfig(method="mp-rgl-onestep", seed=0, il_episodes=40, il_epochs=30, rl_episodes=0, val_episodes=0,
                      num_envs=8)
    tr = Trainer(cfg, None, progress=False).learn()
    seeds = benchmark_seeds("val")[:20]
    il = evaluate(tr.policy, seeds, cfg.env, num_envs=20)
    rng = np.random.default_rng(0)
    rand = summarize(run_episodes(make_envs(cfg.env, 20), seeds,
                                  lambda s, b: [int(a) for a in rng.integers(0, 81, len(s))], keep_obs=False),
                     cfg.env)
    assert il["success"] >= rand["success"] + 0.2
    assert il["avg_return"] > rand["avg_return"] + 0.05


# --------------------------------------------------------------------------- pretrained
@pytest.mark.parametrize("name", PRETRAINED_NAMES)
def test_load_pretrained_loads_and_acts(name):
    shipped = available()
    assert name == "orca" or shipped[name], f"no checkpoint shipped for {name}"
    policy = load_pretrained(name)
    assert policy.method == name
    continuous = name == "orca"
    env = CrowdNavEnv(action_type="continuous" if continuous else "discrete")
    obs, _ = env.reset(seed=benchmark_seeds("test")[0])
    for _ in range(3):
        action, _ = policy.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        if term or trunc:
            break


def test_load_pretrained_errors():
    with pytest.raises(ValueError, match="valid names"):
        load_pretrained("sarl")
    with pytest.raises(FileNotFoundError, match="seed"):
        load_pretrained("rgl-linear", seed=987654)
    assert set(PRETRAINED_NAMES) == set(POLICY_NAMES) | set(SB3_NAMES)  # our methods, and the SB3-trained ones


def _autograd_and_hand_written(f, robot, humans, mask, target, nxt, motion_weight):
    """(losses, grads) of autograd through ``f.forward`` and of ``f.loss_and_grad``."""
    v, pred = f(robot, humans, mask)
    lv = ((v - target) ** 2).mean()
    lm = torch.zeros(())
    if pred is not None:
        w = mask[..., None]
        lm = (((pred - nxt) ** 2) * w).sum() / (w.sum() * 5).clamp(min=1.0)
    params = f.optimizer_params()
    for q in params:
        q.grad = None
    (lv + motion_weight * lm).backward()
    want = [q.grad.clone() for q in params]
    for q in params:
        q.grad = None
    got_l = f.loss_and_grad(robot, humans, mask, target, nxt, motion_weight=motion_weight)
    return (lv.detach(), lm.detach()), want, got_l, [q.grad for q in params]


@pytest.mark.parametrize("method", ["mp-rgl", "rgl-linear", "mp-rgl-robot-centric"])
def test_hand_written_gradients_equal_autograd(method):
    """FusedGraphs.loss_and_grad: the same losses as the stacked forward and the same gradient for
    every optimised parameter as autograd, with padded humans, a sample without humans, motion
    weight 0.5; for RGL-Linear (one graph) the forward is the value network's own; for MP-RGL with
    the robot-centric f_V (first layers of per-graph shapes) the forward is both networks' own."""
    from rgl_agent.nets import MotionNetwork, MPRGLValueNetwork, RGLLinearValueNetwork
    from rgl_agent.training.fused import FusedGraphs

    torch.manual_seed(3)
    value = MPRGLValueNetwork() if method == "mp-rgl" else RGLLinearValueNetwork()
    motion = None if method == "rgl-linear" else MotionNetwork()
    f = FusedGraphs(value, motion)
    b, n = 12, 4
    robot, humans, nxt = torch.randn(b, 9), torch.randn(b, n, 5), torch.randn(b, n, 5)
    mask, target = torch.ones(b, n), torch.randn(b)
    mask[2, 1:] = 0
    mask[5] = 0
    if method == "rgl-linear":
        torch.testing.assert_close(f(robot, humans, mask)[0], value(robot[:, None], humans, mask)[:, 0])
        assert [id(q) for q in f.optimizer_params()] == [id(q) for q in value.parameters()]
    if method == "mp-rgl-robot-centric":
        v, pred = f(robot, humans, mask)
        torch.testing.assert_close(v, value(robot[:, None], humans, mask)[:, 0])
        torch.testing.assert_close(pred, motion(robot, humans, mask)[0])
        # the first layers (per-graph shapes) are optimised as the modules' own parameters, the rest stacked
        own = {id(q) for q in f.optimizer_params()}
        assert {id(value.graph.f_r[0].weight), id(motion.graph.f_h[0].weight)} <= own
        assert len(f.per_graph) == 4 and len(f.stacked) == 11 - 2
    want_l, want, got_l, got = _autograd_and_hand_written(f, robot, humans, mask, target, nxt, 0.5)
    torch.testing.assert_close(got_l[0], want_l[0])
    torch.testing.assert_close(got_l[1], want_l[1])
    n_params = {"mp-rgl": 11 + 8 + 4, "rgl-linear": 11 + 8, "mp-rgl-robot-centric": 9 + 4 + 8 + 4}[method]
    assert len(got) == len(want) == n_params  # graph params (stacked, per-graph), value head, motion head
    for g_want, g_got in zip(want, got):
        assert g_got is not None and g_got.shape == g_want.shape
        torch.testing.assert_close(g_got, g_want, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("method, value_frame", [("mp-rgl-multistep", "world"), ("rgl-linear", "world"),
                                                 ("mp-rgl-multistep", "robot-centric"), ("lm-sarl-linear", "world")])
def test_fused_update_equals_the_eager_one(tmp_path, method, value_frame):
    """The hand-written update (MP-RGL: f_V + f_P stacked, also with the robot-centric f_V; RGL-Linear:
    its value graph; LM-SARL: its value network) computes the same losses and steps as autograd on
    the eager networks, and the policy's modules (planner, save/load) see the optimised weights."""
    cfg = tiny(method=method, il_epochs=0, rl_episodes=0, val_episodes=0, value_frame=value_frame)
    a = Trainer(cfg, None, progress=False).learn()
    b = Trainer(cfg.replace(fused_update=False), None, progress=False).learn()
    assert a.fused is not None and b.fused is None
    idx = torch.randint(0, len(a.memory), (5, 20), generator=torch.Generator().manual_seed(0))
    la, ma = a._train_on(idx, lambda i: a.memory.mc_value[i])
    lb, mb = b._train_on(idx, lambda i: b.memory.mc_value[i])
    torch.testing.assert_close(torch.stack(la), torch.stack(lb), rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(torch.stack(ma), torch.stack(mb), rtol=1e-5, atol=1e-7)
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert any(not torch.equal(x, y)
               for x, y in zip(sa.values(), Trainer(cfg, None, progress=False).policy.state_dict().values()))
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=1e-4, atol=1e-5)
    a.save(tmp_path / "p.safetensors")
    from rgl_agent import load_policy

    p = load_policy(tmp_path / "p.safetensors")
    for k, v in p.state_dict().items():
        assert torch.equal(v, sa[k])


def test_async_collection_is_seeded_and_its_first_round_equals_inline_collection(tmp_path):
    """Two async runs with one seed log the same episodes and losses; the first round (both act
    with the post-IL weights) equals the in-process collection's, later rounds act one round
    behind and differ."""
    cfg = tiny(rl_episodes=6)
    logs = []
    for name, c in (("a", cfg), ("b", cfg), ("inline", cfg.replace(async_collection=False))):
        Trainer(c, tmp_path / name, progress=False).learn()
        logs.append([(r["episode"], r["seed"], r["steps"], r["value_loss"])
                     for r in rows(tmp_path / name / "episodes.csv") if r["phase"] == "rl"])
    a, b, inline = logs
    assert a == b and len(a) == 6
    assert a[:2] == inline[:2]  # num_envs = 2: round 0
    assert a != inline


def test_collector_worker_failures_raise_with_the_cause():
    from crowdnav_env import CrowdNavConfig
    from rgl_agent.training.collector import CollectorError, ProcessCollector, RoundSpec

    env = CrowdNavConfig().to_dict()
    with pytest.raises(CollectorError, match="depth"):
        ProcessCollector("mp-rgl-onestep", {"depth": 0}, env, 1)
    col = ProcessCollector("mp-rgl-onestep", {}, env, 1)
    try:
        with pytest.raises(CollectorError, match="no round"):
            col.result()
        col._proc.kill()
        col._proc.join(5)
        with pytest.raises(CollectorError, match="died"):
            col.submit({}, RoundSpec(0, (10_000,), (0.1,), (0, 3, 0)))
    finally:
        col.close()


def test_cli_boolean_settings_are_parsed_strictly(capsys):
    from rgl_agent.training.cli import build_parser

    p = build_parser()
    base = ["--method", "rgl-linear", "--out", "x"]
    assert p.parse_args(base + ["--async-collection", "off"]).async_collection is False
    assert p.parse_args(base + ["--mask-terminal", "True"]).mask_terminal is True
    with pytest.raises(SystemExit):
        p.parse_args(base + ["--async-collection", "ture"])
    err = capsys.readouterr().err
    assert "expected true/false" in err and "'ture'" in err


def test_learn_flushes_denormals_and_restores_the_setting():
    from rgl_agent.training.trainer import flush_denormals

    tiny_value = torch.tensor([1e-39])
    assert float(tiny_value * 1.0) != 0.0
    with flush_denormals() as supported:
        if supported:
            assert float(tiny_value * 1.0) == 0.0
    assert float(tiny_value * 1.0) != 0.0
