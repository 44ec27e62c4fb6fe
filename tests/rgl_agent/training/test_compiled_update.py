"""compile_update: the hand-written update under torch.compile equals the eager one (float32 rounding)."""

from __future__ import annotations

import pytest
import torch

from crowdnav_env import ENV_IDS, CrowdNavConfig
from rgl_agent.training import TrainConfig, Trainer
from rgl_agent.training.config import TrainConfigError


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


def test_a_failing_compile_warns_and_the_updates_run_eagerly(monkeypatch):
    """A compile error (a stand-in torch.compile whose function raises, as inductor does without a C++
    compiler) gives one warning; that update and the later ones are the eager update's, bit for bit."""
    cfg = _tiny("mp-rgl-multistep")
    a = Trainer(cfg.replace(compile_update=True), None, progress=False).learn()
    b = Trainer(cfg, None, progress=False).learn()

    def broken(*args):
        raise RuntimeError("no C++ compiler")

    monkeypatch.setattr(torch, "compile", lambda fn, **kw: broken)
    idx = torch.randint(0, len(a.memory), (3, 20), generator=torch.Generator().manual_seed(0))
    with pytest.warns(RuntimeWarning, match="compile_update: torch.compile of the update failed .*no C\\+\\+ compiler"):
        la, _ = a._train_on(idx, lambda i: a.memory.mc_value[i])
    lb, _ = b._train_on(idx, lambda i: b.memory.mc_value[i])
    assert a.updater._compiled is not None and a.updater._compiled.failed
    assert torch.equal(torch.stack(la), torch.stack(lb))
    for (k, x), y in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert torch.equal(x, y), k
