"""Transition models and the d-step planner against hand computations and a loop-based reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from crowdnav_env import CrowdNavConfig, RewardFunction, action_table
from rgl_agent.models import LearnedModel, LinearModel, RobotKinematics
from rgl_agent.nets import MotionNetwork, MPRGLValueNetwork, RGLLinearValueNetwork
from rgl_agent.planner import Planner

CFG = CrowdNavConfig()
GAMMA = CFG.gamma_step
DT = CFG.time_step


def test_gamma_step_is_the_benchmark_value():
    assert GAMMA == pytest.approx(0.974004, abs=1e-6)


# --------------------------------------------------------------------------- models
def test_linear_model_moves_humans_by_v_dt_and_keeps_velocity():
    model = LinearModel("holonomic", 0.25)
    humans = torch.tensor([[[1.0, 2.0, 0.4, -0.8, 0.3], [0.0, 0.0, 0.0, 0.0, 0.5]]])
    nxt = model.predict_humans(torch.zeros(1, 9), humans, torch.ones(1, 2))
    expected = torch.tensor([[[1.1, 1.8, 0.4, -0.8, 0.3], [0.0, 0.0, 0.0, 0.0, 0.5]]])
    torch.testing.assert_close(nxt, expected)
    assert model.network_calls == 0


def test_holonomic_robot_moves_with_the_action_velocity():
    kin = RobotKinematics("holonomic", 0.25)
    robot = torch.tensor([[0.0, -4.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0, math.pi / 2]])
    actions = torch.tensor([[0.0, 1.0], [0.5, 0.0], [3.0, 4.0]])  # the last is capped at v_pref
    nxt, vel = kin.step(robot, actions)
    assert nxt.shape == (1, 3, 9)
    torch.testing.assert_close(vel[0], torch.tensor([[0.0, 1.0], [0.5, 0.0], [0.6, 0.8]]))
    torch.testing.assert_close(nxt[0, :, 0:2], torch.tensor([[0.0, -3.75], [0.125, -4.0], [0.15, -3.8]]))
    torch.testing.assert_close(nxt[0, :, 2:4], vel[0])
    torch.testing.assert_close(nxt[0, :, 4:], robot[:, 4:].expand(3, 5))


def test_unicycle_robot_turns_then_moves():
    kin = RobotKinematics("unicycle", 0.5)
    robot = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0, 0.0]])
    nxt, vel = kin.step(robot, torch.tensor([[1.0, math.pi / 2], [0.5, -math.pi / 2]]))
    torch.testing.assert_close(vel[0], torch.tensor([[0.0, 1.0], [0.0, -0.5]]), atol=1e-6, rtol=0)
    torch.testing.assert_close(nxt[0, :, 8], torch.tensor([math.pi / 2, 3 * math.pi / 2]))
    torch.testing.assert_close(nxt[0, :, 0:2], torch.tensor([[0.0, 0.5], [0.0, -0.25]]), atol=1e-6, rtol=0)


def test_learned_model_uses_the_motion_network_once():
    torch.manual_seed(0)
    net = MotionNetwork()
    model = LearnedModel(net, "holonomic", 0.25)
    robot, humans, mask = torch.randn(2, 9), torch.randn(2, 3, 5), torch.ones(2, 3)
    torch.testing.assert_close(model.predict_humans(robot, humans, mask), net(robot, humans, mask)[0])
    assert model.network_calls == 1


# --------------------------------------------------------------------------- one-step score by hand
def _toy():
    """Robot at the origin (goal far up), one human 1 m to its right walking towards it."""
    robot = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0, math.pi / 2]])
    humans = torch.tensor([[[1.0, 0.0, -1.0, 0.0, 0.3]]])
    return robot, humans, torch.ones(1, 1)


def test_one_step_score_is_reward_plus_discounted_value_by_hand():
    torch.manual_seed(0)
    value = RGLLinearValueNetwork()
    planner = Planner(
        value, LinearModel("holonomic", DT), RewardFunction.from_config(CFG), action_table("holonomic", 1.0), GAMMA
    )
    robot, humans, mask = _toy()
    with torch.no_grad():
        e = planner.expand(robot, humans, mask)
        # action -> (its velocity, the reward worked out by hand)
        cases = {
            1 + 0 * 5 + 4: ((1.0, 0.0), -0.25),  # full speed at the human: gap 1 - 2*0.25 - 0.6 < 0
            0: ((0.0, 0.0), (0.75 - 0.6 - 0.2) * 0.5 * DT),  # stop: closest gap 0.15 m -> discomfort
            1 + 8 * 5 + 4: ((-1.0, 0.0), 0.0),  # run away at the human's speed: gap stays 0.4 m
        }
        for a, ((vx, vy), reward) in cases.items():
            nxt_robot = torch.tensor([[[vx * DT, vy * DT, vx, vy, 0.3, 0.0, 4.0, 1.0, math.pi / 2]]])
            nxt_humans = torch.tensor([[[0.75, 0.0, -1.0, 0.0, 0.3]]])
            v = value(nxt_robot, nxt_humans, mask)[0, 0].item()
            assert e.reward[0, a].item() == pytest.approx(reward, abs=1e-6)
            assert e.score[0, a].item() == pytest.approx(reward + GAMMA * v, abs=1e-5)
        assert e.done[0, 1 + 0 * 5 + 4] and not e.done[0, 0]


def test_goal_reached_gives_the_success_reward():
    planner = Planner(
        RGLLinearValueNetwork(),
        LinearModel("holonomic", DT),
        RewardFunction.from_config(CFG),
        action_table("holonomic", 1.0),
        GAMMA,
    )
    robot = torch.tensor([[0.0, 3.6, 0.0, 1.0, 0.3, 0.0, 4.0, 1.0, math.pi / 2]])
    humans = torch.tensor([[[9.0, 9.0, 0.0, 0.0, 0.3]]])
    with torch.no_grad():
        e = planner.expand(robot, humans, torch.ones(1, 1))
    up = 1 + 4 * 5 + 4  # 1 m/s along +y ends at (0, 3.85): 0.15 m from the goal
    assert e.reward[0, up].item() == pytest.approx(1.0) and e.done[0, up]
    assert e.reward[0, 0].item() == 0.0  # standing still 0.4 m away: not reached


# --------------------------------------------------------------------------- reference search
class Reference:
    """A plain, one-state-at-a-time implementation of the d-step recursion in docs/agents.md (loops, no batching)."""

    def __init__(self, value, model, actions, kinematics="holonomic"):
        self.value, self.model = value, model
        self.actions = np.asarray(actions, dtype=np.float64)
        self.rf = RewardFunction.from_config(CFG)

    def V1(self, s):
        robot, humans, mask = s
        return float(self.value(robot[None, None], humans[None], mask[None])[0, 0])

    def successor(self, s, a, next_humans):
        robot, _, mask = s
        vx, vy = self.actions[a]
        speed = math.hypot(vx, vy)
        v_pref = float(robot[7])
        if speed > v_pref:
            vx, vy = vx * v_pref / speed, vy * v_pref / speed
        r = robot.clone()
        r[0], r[1], r[2], r[3] = robot[0] + vx * DT, robot[1] + vy * DT, vx, vy
        return (r, next_humans, mask), (vx, vy)

    def reward(self, s, vel, next_humans):
        robot, humans, mask = (t.double().numpy() for t in s)
        nh = next_humans.double().numpy()
        dmin = math.inf
        for j in range(len(mask)):
            if mask[j] < 0.5:
                continue
            px, py = humans[j, 0] - robot[0], humans[j, 1] - robot[1]
            vx, vy = nh[j, 2] - vel[0], nh[j, 3] - vel[1]
            vv = vx * vx + vy * vy
            t = 0.0 if vv == 0 else min(max(-(px * vx + py * vy) / vv, 0.0), DT)
            dmin = min(dmin, math.hypot(px + t * vx, py + t * vy) - robot[4] - humans[j, 4])
        ex, ey = robot[0] + vel[0] * DT - robot[5], robot[1] + vel[1] * DT - robot[6]
        return float(self.rf(float(dmin), bool(math.hypot(ex, ey) < robot[4])))

    def one_step(self, s):
        """[(score, reward, successor)] for every action."""
        robot, humans, mask = s
        next_humans = self.model.predict_humans(robot[None], humans[None], mask[None])[0]
        out = []
        for a in range(len(self.actions)):
            s2, vel = self.successor(s, a, next_humans)
            r = self.reward(s, vel, next_humans)
            out.append((r + GAMMA * self.V1(s2), r, s2))
        return out

    def top(self, steps, w):
        order = sorted(range(len(steps)), key=lambda a: -steps[a][0])
        return order[:w]

    def Vd(self, s, d, w):
        v1 = self.V1(s)
        if d == 1:
            return v1
        steps = self.one_step(s)
        if d == 2:  # V^1 of the successors is the one-step score's own V
            best = max(score for score, _, _ in [steps[a] for a in self.top(steps, w)])
        else:
            best = max(steps[a][1] + GAMMA * self.Vd(steps[a][2], d - 1, w) for a in self.top(steps, w))
        return v1 / d + (d - 1) / d * best

    def act(self, s, d, w):
        steps = self.one_step(s)
        if d == 1:
            q = {a: steps[a][0] for a in range(len(steps))}
        else:
            q = {a: steps[a][1] + GAMMA * self.Vd(steps[a][2], d, w) for a in self.top(steps, w)}
        return max(q, key=q.get), q


def _scene(n_pad=1):
    """A crowded state near the goal: successes, collisions and discomfort among the actions;
    plus padded slots with garbage."""
    robot = torch.tensor([0.1, 3.3, 0.2, 0.8, 0.3, 0.0, 4.0, 1.0, math.pi / 2])
    humans = torch.tensor(
        [
            [0.8, 3.4, -0.9, 0.1, 0.3],
            [-0.5, 3.9, 0.3, -0.6, 0.3],
            [0.2, 2.5, 0.0, 0.7, 0.3],
            [2.0, 1.0, -0.5, 0.5, 0.3],
        ]
        + [[5.0, -5.0, 9.0, 9.0, 1.0]] * n_pad
    )
    mask = torch.tensor([1.0] * 4 + [0.0] * n_pad)
    return robot, humans, mask


def _mp_rgl(seed=0):
    torch.manual_seed(seed)
    return MPRGLValueNetwork(), LearnedModel(MotionNetwork(), "holonomic", DT)


def _check_against_reference(planner, ref, state, d, w):
    robot, humans, mask = state
    with torch.no_grad():
        result = planner.plan(robot[None], humans[None], mask[None], depth=d, width=w)
        action, q = ref.act(state, d, w)
    assert result.action.item() == action
    expanded = sorted(q)
    assert sorted(torch.nonzero(~torch.isnan(result.planned_values[0])).flatten().tolist()) == expanded
    got = result.planned_values[0, expanded].double().numpy()
    np.testing.assert_allclose(got, [q[a] for a in expanded], atol=2e-5, rtol=0)
    return result


def test_full_width_depth_two_equals_exhaustive_search_over_81_actions():
    value, model = _mp_rgl()
    table = action_table("holonomic", 1.0)
    planner = Planner(value, model, RewardFunction.from_config(CFG), table, GAMMA, depth=2, width=2)
    ref = Reference(value, model, table)
    r = _check_against_reference(planner, ref, _scene(), d=2, w=81)
    # 81 successors at level 1 = 6561 graphs: their value calls are chunked (2048 per call)
    assert r.forward_calls == planner.calls_per_decision(width=81) == 1 + 1 + 1 + 4
    assert r.predicted_humans.shape == (1, 2, 5, 5) and r.plan_actions.shape == (1, 2)


def test_depth_three_exhaustive_and_clipped_on_a_small_action_set():
    value, model = _mp_rgl(1)
    table = action_table("holonomic", 1.0)[[0, 5, 15, 25, 35, 45, 55, 65, 75]]  # stop + 8 headings at 1 m/s
    planner = Planner(value, model, RewardFunction.from_config(CFG), table, GAMMA)
    ref = Reference(value, model, table)
    _check_against_reference(planner, ref, _scene(), d=3, w=9)  # exhaustive
    _check_against_reference(planner, ref, _scene(), d=3, w=2)  # clipped at every node


def test_clipped_multistep_and_onestep_match_the_reference():
    value, model = _mp_rgl(2)
    table = action_table("holonomic", 1.0)
    planner = Planner(value, model, RewardFunction.from_config(CFG), table, GAMMA, depth=2, width=2)
    ref = Reference(value, model, table)
    r = _check_against_reference(planner, ref, _scene(), d=2, w=2)
    assert int(torch.isfinite(r.planned_values).sum()) == 2
    assert r.forward_calls == 4  # f_P + f_V at the root, f_P + f_V over both expanded successors
    r1 = _check_against_reference(planner, ref, _scene(), d=1, w=81)
    torch.testing.assert_close(r1.planned_values, r1.action_values)
    assert r1.forward_calls == 2


def test_predicted_humans_follow_the_chosen_plan():
    value, model = _mp_rgl(3)
    table = action_table("holonomic", 1.0)
    planner = Planner(value, model, RewardFunction.from_config(CFG), table, GAMMA, depth=3, width=3)
    robot, humans, mask = _scene()
    with torch.no_grad():
        r = planner.plan(robot[None], humans[None], mask[None])
        # replay the plan step by step with the model
        s_robot, s_humans = robot[None], humans[None]
        for step in range(3):
            nh = model.predict_humans(s_robot, s_humans, mask[None])
            torch.testing.assert_close(r.predicted_humans[0, step], nh[0])
            nr, _ = model.step_robot(s_robot, planner.actions[r.plan_actions[0, step : step + 1]])
            s_robot, s_humans = nr[:, 0], nh
    assert r.plan_actions[0, 0] == r.action[0]


def test_batch_of_observations_equals_one_at_a_time_and_padding_changes_nothing():
    value, model = _mp_rgl(4)
    planner = Planner(
        value, model, RewardFunction.from_config(CFG), action_table("holonomic", 1.0), GAMMA, depth=2, width=2
    )
    g = torch.Generator().manual_seed(0)
    robot = torch.stack([_scene()[0]] * 5) + torch.randn(5, 9, generator=g) * torch.tensor(
        [0.3, 0.3, 0.1, 0.1, 0, 0, 0, 0, 0]
    )
    humans = torch.stack([_scene(n_pad=3)[1]] * 5) + torch.randn(5, 7, 5, generator=g) * 0.2
    mask = torch.stack([_scene(n_pad=3)[2]] * 5)
    with torch.no_grad():
        batched = planner.plan(robot, humans, mask)
        for b in range(5):
            one = planner.plan(robot[b : b + 1], humans[b : b + 1], mask[b : b + 1])
            assert one.action.item() == batched.action[b].item()
            torch.testing.assert_close(one.action_values[0], batched.action_values[b], atol=1e-5, rtol=1e-5)
            unpadded = planner.plan(robot[b : b + 1], humans[b : b + 1, :4], mask[b : b + 1, :4])
            assert unpadded.action.item() == batched.action[b].item()
            torch.testing.assert_close(unpadded.action_values[0], batched.action_values[b], atol=1e-5, rtol=1e-5)


def test_chunked_value_calls_give_the_same_plan():
    value, model = _mp_rgl(5)
    table = action_table("holonomic", 1.0)
    robot, humans, mask = (t[None].repeat(6, *([1] * t.ndim)) for t in _scene())
    whole = Planner(value, model, RewardFunction.from_config(CFG), table, GAMMA, depth=2, width=2, chunk_graphs=10**6)
    chunked = Planner(value, model, RewardFunction.from_config(CFG), table, GAMMA, depth=2, width=2, chunk_graphs=200)
    with torch.no_grad():
        a, b = whole.plan(robot, humans, mask), chunked.plan(robot, humans, mask)
    torch.testing.assert_close(a.action_values, b.action_values)
    assert torch.equal(a.action, b.action)
    assert a.forward_calls == 4 and b.forward_calls == chunked.calls_per_decision(batch=6) > 4


def test_depth_and_width_are_validated_and_overridable():
    value, model = _mp_rgl()
    planner = Planner(
        value, model, RewardFunction.from_config(CFG), action_table("holonomic", 1.0), GAMMA, depth=2, width=2
    )
    assert (planner.depth, planner.width) == (2, 2)
    assert planner.calls_per_decision() == 4 and planner.calls_per_decision(depth=1) == 2
    with pytest.raises(ValueError, match="depth"):
        Planner(value, model, RewardFunction.from_config(CFG), action_table("holonomic", 1.0), GAMMA, depth=0)
    with pytest.raises(ValueError, match="width"):
        planner.plan(*(t[None] for t in _scene()), width=0)
    assert (
        Planner(value, model, RewardFunction.from_config(CFG), action_table("holonomic", 1.0), GAMMA, width=500).width
        == 81
    )


def test_reward_reads_the_env_reward_config():
    cfg = CFG.replace(collision_penalty=-3.0, discomfort_dist=0.5)
    planner = Planner(
        RGLLinearValueNetwork(),
        LinearModel("holonomic", DT),
        RewardFunction.from_config(cfg),
        action_table("holonomic", 1.0),
        GAMMA,
    )
    robot, humans, mask = _toy()
    with torch.no_grad():
        e = planner.expand(robot, humans, mask)
    assert e.reward[0, 1 + 4].item() == pytest.approx(-3.0)
    assert e.reward[0, 0].item() == pytest.approx((0.15 - 0.5) * 0.5 * DT, abs=1e-6)


def test_zero_real_humans_plans_finitely():
    value, model = _mp_rgl()
    planner = Planner(
        value, model, RewardFunction.from_config(CFG), action_table("holonomic", 1.0), GAMMA, depth=2, width=2
    )
    robot, humans, _ = _scene()
    with torch.no_grad():
        r = planner.plan(robot[None], humans[None], torch.zeros(1, 5))
    assert torch.isfinite(r.action_values).all()
    assert torch.all(planner.expand(robot[None], humans[None], torch.zeros(1, 5)).reward[0, 1:] >= 0)


def test_mask_terminal_drops_the_bootstrap_after_a_collision():
    torch.manual_seed(0)
    value = RGLLinearValueNetwork()
    table = action_table("holonomic", 1.0)
    plain = Planner(value, LinearModel("holonomic", DT), RewardFunction.from_config(CFG), table, GAMMA)
    masked = Planner(
        value, LinearModel("holonomic", DT), RewardFunction.from_config(CFG), table, GAMMA, mask_terminal=True
    )
    with torch.no_grad():
        e1, e2 = plain.expand(*_toy()), masked.expand(*_toy())
    a = 1 + 4
    assert e2.score[0, a].item() == pytest.approx(-0.25)
    assert e1.score[0, a].item() == pytest.approx(-0.25 + GAMMA * e1.values[0, a].item(), abs=1e-6)
    torch.testing.assert_close(e1.score[0, 0], e2.score[0, 0])
