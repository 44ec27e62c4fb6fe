"""compile_update: the hand-written update under torch.compile equals the eager one (float32 rounding)."""

from __future__ import annotations

import pytest
import torch
from gymnasium import spaces

from crowdnav_env import ENV_IDS, CrowdNavConfig
from crowdnav_env.observation import observation_space
from rgl_agent.policies import make_policy
from rgl_agent.training import ReplayMemory, TrainConfig, Trainer
from rgl_agent.training.config import TrainConfigError
from rgl_agent.training.updates import Updater


def _tiny(method: str, **kw) -> TrainConfig:
    return TrainConfig(method=method, seed=3, il_episodes=6, il_epochs=0, rl_episodes=0, train_batches=5,
                       batch_size=20, val_episodes=0, num_envs=2, **kw)


def test_compile_update_needs_the_hand_written_update():
    with pytest.raises(TrainConfigError, match="needs fused_update=True"):
        _tiny("mp-rgl-multistep", compile_update=True, fused_update=False)
    with pytest.raises(TrainConfigError, match="compile_update must be True or False, got 1"):
        _tiny("mp-rgl-multistep", compile_update=1)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["mp-rgl-multistep", "lm-sarl-linear"])
def test_compiled_update_steps_as_the_eager_one_and_other_batch_sizes_run_eagerly(method):
    """Five compiled updates give the eager losses and weights to float32 rounding; a minibatch
    of another size (IL's last) runs the eager function, so it compiles nothing new."""
    _assert_compiled_steps_as_eager(_tiny(method))


@pytest.mark.slow
def test_compiled_update_with_obstacle_nodes_steps_as_the_eager_one():
    """RGL-Linear with obstacle nodes in CrowdObstacles-v0 (the minibatch's obstacle nodes gathered
    outside the compiled function): five compiled updates give the eager losses and weights."""
    world = CrowdNavConfig.from_kwargs(**ENV_IDS["CrowdObstacles-v0"], time_limit=8.0)
    _assert_compiled_steps_as_eager(_tiny("rgl-linear", env=world, obstacle_nodes=True))


def _assert_compiled_steps_as_eager(cfg: TrainConfig) -> None:
    """Five compiled updates of ``cfg``'s trainer give the eager hand-written update's losses and
    weights to float32 rounding; a minibatch of another size runs eagerly."""
    a = Trainer(cfg.replace(compile_update=True), None, progress=False).learn()
    b = Trainer(cfg, None, progress=False).learn()
    idx = torch.randint(0, len(a.memory), (5, 20), generator=torch.Generator().manual_seed(0))
    la, ma = a._train_on(idx, lambda i: a.memory.mc_value[i])
    lb, mb = b._train_on(idx, lambda i: b.memory.mc_value[i])
    assert a.updater._compiled is not None  # compiled, no fallback
    torch.testing.assert_close(torch.stack(la), torch.stack(lb), rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(torch.stack(ma), torch.stack(mb), rtol=1e-5, atol=1e-7)
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=1e-4, atol=1e-5)
    small = idx[0, :7]
    assert not a.updater._uses_compiled(a.memory.robot[small])
    torch.testing.assert_close(a.updater.update(small, a.memory.mc_value[small])[0],
                               b.updater.update(small, b.memory.mc_value[small])[0], rtol=1e-5, atol=1e-7)


def test_a_failing_compile_warns_and_the_updates_run_eagerly():
    """A compile error (a stand-in that raises, as inductor does without a C++ compiler) gives one
    warning; that update and the later ones are the eager update's, bit for bit."""
    cfg = _tiny("mp-rgl-multistep")
    a = Trainer(cfg.replace(compile_update=True), None, progress=False).learn()
    b = Trainer(cfg, None, progress=False).learn()

    def broken(*args):
        raise RuntimeError("no C++ compiler")

    a.updater._compiled = broken
    idx = torch.randint(0, len(a.memory), (3, 20), generator=torch.Generator().manual_seed(0))
    with pytest.warns(RuntimeWarning, match="compile_update: torch.compile of the update failed .*no C\\+\\+ compiler"):
        la, _ = a._train_on(idx, lambda i: a.memory.mc_value[i])
    lb, _ = b._train_on(idx, lambda i: b.memory.mc_value[i])
    assert a.updater._compiled is None
    assert torch.equal(torch.stack(la), torch.stack(lb))
    for (k, x), y in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert torch.equal(x, y), k


@pytest.mark.slow
@pytest.mark.parametrize("method", ["mp-rgl-multistep", "lm-sarl-linear"])
def test_compiled_update_on_zero_human_slots_steps_as_the_eager_one_on_one_masked_slot(method):
    """A memory of 0 human slots compiles its update (zero-size human dims, no fallback) and three compiled
    steps give the losses and weights of the eager update on the same states with one masked slot."""
    b = 20
    g = torch.Generator().manual_seed(3)
    robot = torch.randn(b, 9, generator=g)
    robot[:, 4], robot[:, 7] = 0.3, 1.0
    humans, next_humans, target = torch.randn(b, 1, 5, generator=g), torch.randn(b, 1, 5, generator=g), torch.randn(b)
    runs = []
    for slots, compiled in ((0, True), (1, False)):
        policy = make_policy(method, observation_space(CrowdNavConfig(), slots), spaces.Discrete(81), seed=0)
        updater = Updater(policy, ReplayMemory(8, slots),
                          TrainConfig(method=method, batch_size=b, compile_update=compiled))
        losses = [torch.stack(updater.step(robot, humans[:, :slots], torch.zeros(b, slots), target,
                                           next_humans[:, :slots])) for _ in range(3)]
        assert (updater._compiled is not None) == compiled  # compiled, no fallback
        runs.append((torch.stack(losses), policy.state_dict()))
    (losses0, weights0), (losses1, weights1) = runs
    torch.testing.assert_close(losses0, losses1, rtol=1e-5, atol=1e-7)
    for k in weights0:
        torch.testing.assert_close(weights0[k], weights1[k], rtol=1e-4, atol=1e-5, msg=k)
