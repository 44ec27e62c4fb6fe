"""The one evaluation function and the one policy resolver: hand-checkable metrics on scripted
episodes, worker parity, any crowd size, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crowdnav_env import CrowdNavConfig, benchmark_seeds
from crowdnav_env.metrics import return_upper_bound, summarize
from rgl_agent import load_pretrained
from rgl_agent.evaluation import PolicySpec, evaluate, evaluate_specs, resolve_policy

GAMMA = 0.9 ** 0.25
UP = 1 + 4 * 5 + 4  # full speed (speed index 4) towards +y (heading index 4 of 16)


class StraightLine:
    """Full speed towards +y, for a single or a batched observation."""

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        batch = np.asarray(observation["robot"]).ndim == 2
        n = len(observation["robot"]) if batch else 1
        actions = np.full(n, UP)
        return (actions if batch else actions[0]), state


def straight_line(env):
    return StraightLine()


def strip_timing(records):
    return [{k: v for k, v in r.items() if k != "decision_ms_batched"} for r in records]


def test_straight_line_on_an_empty_crowd_matches_the_hand_computed_metrics():
    seeds = [1000, 1001, 1002]
    result = evaluate(PolicySpec("script", factory=straight_line), seeds, {"human_num": 0}, workers=1)
    assert [r["seed"] for r in result.records] == seeds
    for r in result.records:
        assert r["event"] == "success" and r["steps"] == 31 and r["nav_time"] == pytest.approx(7.75)
        # one reward, +1, on step 31: the return from step s is gamma^(30 - s)
        assert r["avg_return"] == pytest.approx(sum(GAMMA**j for j in range(31)) / 31)
        assert r["discounted_return"] == pytest.approx(GAMMA**30)
        assert r["path_length"] == pytest.approx(7.75)
        assert r["discomfort_steps"] == 0 and r["method"] == "script"
    s = result.summary
    assert (s["success"], s["collision"], s["timeout"]) == (1.0, 0.0, 0.0)
    assert s["nav_time"] == pytest.approx(7.75) and s["extra_time"] == pytest.approx(-0.25)
    assert s["max_diff"] == pytest.approx(return_upper_bound(CrowdNavConfig()) - s["avg_return"])
    assert return_upper_bound(CrowdNavConfig()) == pytest.approx(0.6846, abs=1e-4)
    assert math.isnan(s["discomfort_min_dist"]) and s["discomfort_per_s"] == 0.0


def test_summary_of_mixed_outcomes_matches_the_hand_computed_rates():
    cfg = CrowdNavConfig()
    base = {"steps": 4, "discounted_return": 0.0, "avg_return": 0.0, "path_length": 1.0}
    recs = [
        {**base, "event": "success", "nav_time": 10.0, "discomfort_steps": 2, "discomfort_min_dist_sum": 0.2,
         "avg_return": 0.5},
        {**base, "event": "success", "nav_time": 12.0, "discomfort_steps": 0, "discomfort_min_dist_sum": 0.0,
         "avg_return": 0.3},
        {**base, "event": "collision", "nav_time": 3.0, "discomfort_steps": 1, "discomfort_min_dist_sum": 0.05,
         "avg_return": -0.2},
        {**base, "event": "timeout", "nav_time": 30.0, "discomfort_steps": 0, "discomfort_min_dist_sum": 0.0,
         "avg_return": 0.0},
    ]
    s = summarize(recs, cfg)
    assert (s["success"], s["collision"], s["timeout"]) == (0.5, 0.25, 0.25)
    assert s["extra_time"] == pytest.approx(11.0 - 8.0)
    assert s["avg_return"] == pytest.approx(0.15)
    assert s["discomfort_per_s"] == pytest.approx(3 / 55.0)
    assert s["discomfort_min_dist"] == pytest.approx(0.25 / 3)


def test_two_workers_give_the_records_of_one_process():
    spec = PolicySpec("orca", policy_kwargs={"safety_margin": 0.1}, env_overrides={"action_type": "continuous"})
    seeds = list(range(1000, 1060))  # more than two lock-step chunks
    one = evaluate(spec, seeds, {}, workers=1)
    two = evaluate(spec, seeds, {}, workers=2)
    assert strip_timing(one.records) == strip_timing(two.records)
    assert one.summary == two.summary
    assert {r["event"] for r in one.records} <= {"success", "collision", "timeout"}


def test_a_policy_object_and_its_spec_give_the_same_records():
    seeds = benchmark_seeds("val")[:6]
    spec = PolicySpec("rgl-linear", train_seed=0)
    by_spec = evaluate(spec, seeds, CrowdNavConfig(), workers=1)
    by_object = evaluate(load_pretrained("rgl-linear", seed=0), seeds)
    assert [r["event"] for r in by_spec.records] == [r["event"] for r in by_object.records]
    assert [r["avg_return"] for r in by_spec.records] == [r["avg_return"] for r in by_object.records]


@pytest.mark.parametrize("human_num", [0, 1, 10, 20])
def test_a_shipped_checkpoint_evaluates_at_any_crowd_size(human_num):
    result = evaluate(PolicySpec("mp-rgl-multistep", train_seed=0), [1000, 1001], {"human_num": human_num}, workers=1)
    assert len(result.records) == 2
    assert all(r["event"] in ("success", "collision", "timeout") for r in result.records)


def test_evaluate_specs_returns_one_evaluation_per_spec_in_order():
    specs = [PolicySpec("script", factory=straight_line, label="a"),
             PolicySpec("orca", env_overrides={"action_type": "continuous"})]
    a, b = evaluate_specs(specs, {"human_num": 2}, [1000, 1001, 1002], workers=1)
    assert [r["method"] for r in a.records] == ["a"] * 3 and [r["method"] for r in b.records] == ["orca"] * 3


def test_unknown_method_and_missing_checkpoint_fail_before_any_episode(tmp_path):
    with pytest.raises(ValueError, match=r"unknown method 'sarl'; valid are \["):
        evaluate(PolicySpec("sarl"), [1000], {}, workers=1)
    missing = tmp_path / "nope.safetensors"
    with pytest.raises(FileNotFoundError, match="nope.safetensors"):
        evaluate(PolicySpec("mp-rgl-onestep", checkpoint=str(missing)), [1000], {}, workers=1)


@pytest.mark.parametrize("bad, match", [
    ({"workers": 0}, r"workers must be an integer >= 1, got 0"),
    ({"backend": "dask"}, r"backend must be one of \['local', 'ray'\], got 'dask'"),
])
def test_bad_evaluation_settings_raise_naming_the_value(bad, match):
    with pytest.raises(ValueError, match=match):
        evaluate(PolicySpec("orca"), [1000], {}, **bad)


def test_no_seeds_is_an_error():
    with pytest.raises(ValueError, match="at least one seed"):
        evaluate(PolicySpec("orca"), [], {})


def test_a_policy_object_refuses_workers():
    with pytest.raises(ValueError, match="pass a PolicySpec"):
        evaluate(load_pretrained("rgl-linear", seed=0), [1000], workers=2)


def test_resolve_policy_reads_names_files_and_seeds(tmp_path):
    policy = resolve_policy("rgl-linear", seed=1)
    assert policy.method == "rgl-linear"
    path = tmp_path / "p.safetensors"
    policy.save(path)
    again = resolve_policy(str(path))
    obs = {"robot": np.zeros(9, np.float32), "humans": np.zeros((5, 5), np.float32), "mask": np.ones(5, bool)}
    obs["robot"][[4, 6, 7, 8]] = [0.3, 4.0, 1.0, math.pi / 2]
    obs["humans"][:, 4] = 0.3
    obs["humans"][:, 0] = np.arange(5) - 2.0
    assert resolve_policy(path).predict(obs)[0] == again.predict(obs)[0] == policy.predict(obs)[0]
    assert resolve_policy("mp-rgl-multistep", seed=0, depth=1, width=1).depth == 1
    orca = resolve_policy("orca", safety_margin=0.2)
    assert orca.method == "orca" and orca.settings()["safety_margin"] == 0.2


@pytest.mark.parametrize("kwargs, error, match", [
    ({"source": "sarl"}, ValueError, r"unknown method 'sarl'"),
    ({"source": "orca", "seed": 1}, ValueError, r"orca has no training seeds"),
    ({"source": "rgl-linear", "seed": 99}, FileNotFoundError, r"seed 99"),
    ({"source": "rgl-linear", "seed": 0, "depth": 2, "colour": 1}, ValueError,
     r"unknown policy setting\(s\) \['colour'\]"),
    ({"source": "orca", "depth": 2}, ValueError, r"does not plan"),
    ({"source": "no/such/file.safetensors"}, FileNotFoundError, r"no/such/file.safetensors does not exist"),
])
def test_resolve_policy_errors_name_the_bad_value(kwargs, error, match):
    with pytest.raises(error, match=match):
        resolve_policy(**kwargs)


def test_resolve_policy_refuses_a_file_of_another_method(tmp_path):
    path = tmp_path / "p.safetensors"
    load_pretrained("rgl-linear", seed=0).save(path)
    with pytest.raises(ValueError, match="holds a 'rgl-linear' policy, not 'mp-rgl-onestep'"):
        resolve_policy(path, expect_method="mp-rgl-onestep")


@pytest.mark.parametrize("seed", [1.0, "0", True])
def test_load_pretrained_rejects_a_seed_that_is_not_an_int(seed):
    with pytest.raises(ValueError, match="seed must be an int"):
        load_pretrained("rgl-linear", seed=seed)


def test_load_pretrained_rejects_a_seed_for_orca():
    with pytest.raises(ValueError, match="orca has no training seeds"):
        load_pretrained("orca", seed=0)


def test_legacy_cases_run_the_original_codes_own_initial_states():
    import itertools

    from crowdnav_env.gym_env import CrowdNavEnv
    from crowdnav_env.legacy import legacy_resets
    from rgl_agent.evaluation import case_seeds
    from rgl_agent.rollout import greedy_chooser

    seeds = case_seeds("legacy", "test")[:3]
    assert seeds == [1000, 1001, 1002] and case_seeds("legacy", "val")[:2] == [0, 1]
    spec = PolicySpec("orca", env_overrides={"action_type": "continuous"})
    records = evaluate_specs([spec], {}, seeds, workers=1, cases="legacy")[0].records
    env = CrowdNavEnv(action_type="continuous")
    policy = spec.build(env)
    choose = greedy_chooser(policy)
    for record, kw in zip(records, itertools.islice(legacy_resets("test", env.config), 3)):
        obs, _ = env.reset(**kw)
        steps = 0
        while True:
            obs, _, term, trunc, info = env.step(choose([0], {k: v[None] for k, v in obs.items()})[0])
            steps += 1
            if term or trunc:
                break
        assert (record["seed"], record["steps"], record["event"]) == (kw["seed"], steps, info["event"] if
                                                                     info["event"] != "none" else "timeout")


def test_trajectories_are_the_evaluated_episodes_with_every_observation_and_info():
    from rgl_agent.evaluation.evaluate import CHUNK, trajectories

    seeds = benchmark_seeds("test")[: CHUNK + 2]  # two chunks, as an evaluation splits them
    spec = PolicySpec("rgl-linear", train_seed=0)
    runs = trajectories(spec, {"human_num": 5}, seeds)
    evaluation = evaluate(spec, seeds, {"human_num": 5}, workers=1)
    assert [t.episode.record.to_dict() for t in runs] == strip_timing(evaluation.records)
    for t in runs:
        steps = t.episode.steps
        assert len(t.episode.obs) == steps + 1 and len(t.infos) == steps == len(t.episode.actions)
        assert t.infos[-1]["event"] == t.episode.record.event
        path = np.hypot(*np.diff(np.stack([o["robot"][:2] for o in t.episode.obs]), axis=0).T).sum()
        assert path == pytest.approx(t.episode.record.path_length, abs=1e-4)  # float32 observations


def test_trajectories_refuse_unknown_cases_and_no_seeds():
    from rgl_agent.evaluation.evaluate import trajectories

    spec = PolicySpec("script", factory=straight_line)
    with pytest.raises(ValueError, match="cases must be one of"):
        trajectories(spec, {"human_num": 0}, [1000], cases="nope")
    with pytest.raises(ValueError, match="at least one seed"):
        trajectories(spec, {"human_num": 0}, [])
