"""Learned policies' observation features, and the shipped policies loaded by name."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import yaml

from needle_gym.benchmark.statistics import wilson_interval
from needle_gym.envs.observation import OBS_INDEX as IDX
from needle_gym.envs.observation import OBS_NAMES
from needle_gym.registry import make_agent
from needle_gym_agents.features import (
    BREATH_S,
    MOTION_NAMES,
    RELATIVE_NAMES,
    SMOOTH_S,
    STEP_S,
    Featurizer,
    PolicyFeatures,
    transform,
)
from needle_gym_agents.residual import wrap_for_policy
from needle_gym_agents.sb3 import TrainConfig, load
from needle_gym_agents.shipped import (
    SEED_FILE,
    is_shipped_name,
    models_dir,
    ship,
    shipped_names,
    shipped_policy,
)
from needle_gym_agents.trainer import train

SHORT = {"medium": "water", "env": {"time_limit_s": 0.5}}  # 10-step episodes
TINY_PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}


def _obs(**values: float) -> np.ndarray:
    obs = np.zeros(len(OBS_NAMES))
    for name, value in values.items():
        obs[IDX[name]] = value
    return obs


def _relative(obs: np.ndarray) -> dict[str, float]:
    out = transform("relative", obs)
    assert out.shape == (len(OBS_NAMES) + len(RELATIVE_NAMES),) and out.dtype == np.float32
    np.testing.assert_array_equal(out[: len(OBS_NAMES)], obs.astype(np.float32))
    return dict(zip(RELATIVE_NAMES, out[len(OBS_NAMES) :].tolist(), strict=True))


def test_relative_features_are_the_errors_a_controller_reasons_with():
    # along +x: tip at 0, target at 10 and 2 mm below; the plan enters at x=-5, depth 12
    f = _relative(_obs(target_x_mm=10, target_y_mm=2, tip_vx_mm_s=3, planned_entry_x_mm=-5,
                       depth_mm=12, frames_since_detection=25))  # fmt: skip
    assert f["image_error_along_mm"] == pytest.approx(10)
    assert f["image_error_lateral_mm"] == pytest.approx(2)  # y down: the target beneath the axis
    assert f["tip_rate_along_mm_s"] == pytest.approx(3)
    assert f["encoder_error_along_mm"] == pytest.approx(15 - 12)
    assert f["image_minus_encoder_mm"] == pytest.approx(10 - 3)
    assert f["retract_error_mm"] == pytest.approx(-12) and f["staleness"] == pytest.approx(0.25)


def test_relative_features_follow_the_estimated_and_the_planned_axes_separately():
    # estimated axis 90 deg (down), planned 0 deg: the image error is along y, the encoder's x
    f = _relative(_obs(target_x_mm=4, target_y_mm=7, angle_deg=90, planned_angle_deg=0))
    assert f["image_error_along_mm"] == pytest.approx(7)
    # lateral = axis x (target - tip): the +x side of a downward axis is its negative side
    assert f["image_error_lateral_mm"] == pytest.approx(-4, abs=1e-5)
    assert f["encoder_error_along_mm"] == pytest.approx(4)


def test_feature_batches_equal_single_observations_and_bad_input_is_refused():
    rng = np.random.default_rng(0)
    batch = rng.uniform(-30, 30, size=(5, len(OBS_NAMES)))
    np.testing.assert_array_equal(transform("relative", batch),
                                  np.stack([transform("relative", o) for o in batch]))  # fmt: skip
    with pytest.raises(ValueError, match="features='stacked'"):
        transform("stacked", batch)
    with pytest.raises(ValueError, match="need the state observation"):
        transform("relative", np.zeros(3))
    with pytest.raises(ValueError, match="features='nope'"):
        TrainConfig(algo="ppo", total_timesteps=10, features="nope")


def test_the_feature_wrapper_extends_the_env_observation():
    env = PolicyFeatures(gym.make("NeedleInsert-v0", medium="water"), "relative")
    raw_env = gym.make("NeedleInsert-v0", medium="water")
    obs, _ = env.reset(seed=3)
    raw, _ = raw_env.reset(seed=3)
    assert env.observation_space.shape == obs.shape == (len(OBS_NAMES) + len(RELATIVE_NAMES),)
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs[: len(OBS_NAMES)], raw)
    env.close(), raw_env.close()


def _motion(f: Featurizer, obs: np.ndarray) -> dict[str, float]:
    out = f(obs)
    assert out.shape == (len(OBS_NAMES) + len(RELATIVE_NAMES) + len(MOTION_NAMES),)
    return dict(zip(MOTION_NAMES, out[-len(MOTION_NAMES):].tolist(), strict=True))


def test_motion_features_find_where_a_breathing_target_dwells():
    # axis +x; the tip rests at x=0 with depth 20; the target breathes along the axis between
    # x=8 and x=11 (period 4 s), 0.5 mm below the axis at the shallow end and 2 mm at the deep
    f = Featurizer("motion")
    steps = int(2 * BREATH_S / STEP_S)
    for i in range(steps):
        phase = np.sin(np.pi * i * STEP_S / 4.0) ** 2  # 0 (shallow) .. 1 (deep)
        m = _motion(f, _obs(target_x_mm=8 + 3 * phase, target_y_mm=0.5 + 1.5 * phase,
                            depth_mm=20))  # fmt: skip
    # smoothed over 0.5 s, the ends of the travel lose a little of it
    assert m["dwell_shallow_error_mm"] == pytest.approx(8, abs=0.15)
    assert m["dwell_deep_error_mm"] == pytest.approx(11, abs=0.15)
    assert m["dwell_shallow_lateral_mm"] == pytest.approx(0.5, abs=0.1)
    assert m["dwell_deep_lateral_mm"] == pytest.approx(2.0, abs=0.1)
    assert m["breath_seen"] == 1.0
    # the target's speed along the axis, d/dt 3 sin^2(pi t / 4), of the smoothed positions:
    # SMOOTH_S late
    t = (steps - 1) * STEP_S - SMOOTH_S
    assert m["target_rate_along_mm_s"] == pytest.approx(3 * np.pi / 4 * np.sin(np.pi * t / 2),
                                                        abs=0.05)  # fmt: skip
    # the history is the target's own position (the tip's motion does not enter it), and it
    # stops while the tip is nearer than NEAR_MM to the seen target
    f.reset()
    for i in range(40):  # the tip advances 0.25 mm a step towards a still target at x=20
        m = _motion(f, _obs(target_x_mm=20, tip_x_mm=0.25 * i, depth_mm=0.25 * i))
    assert m["dwell_shallow_error_mm"] == pytest.approx(20 - 0.25 * 39)
    assert m["dwell_deep_error_mm"] == pytest.approx(20 - 0.25 * 39)
    assert m["target_rate_along_mm_s"] == pytest.approx(0.0, abs=1e-9)
    assert m["breath_seen"] == pytest.approx(40 / (BREATH_S / STEP_S))
    wander = np.random.default_rng(0).uniform(-1.5, 1.5, 40)
    for x in wander:  # at the target, its seen centre wanders: the history keeps its ends
        m = _motion(f, _obs(target_x_mm=20 + x, tip_x_mm=19, depth_mm=19))
    assert m["dwell_shallow_error_mm"] == m["dwell_deep_error_mm"] == pytest.approx(1.0)
    assert m["breath_seen"] == pytest.approx(40 / (BREATH_S / STEP_S))


def test_motion_features_forget_at_reset_and_refuse_batches():
    f = Featurizer("motion")
    for x in (5.0, 9.0, 7.0):
        _motion(f, _obs(target_x_mm=x))
    f.reset()
    m = _motion(f, _obs(target_x_mm=6.0))
    assert m["dwell_shallow_error_mm"] == m["dwell_deep_error_mm"] == pytest.approx(6.0)
    with pytest.raises(ValueError, match="one at a time"):
        f(np.zeros((2, len(OBS_NAMES))))
    with pytest.raises(ValueError, match="keep an episode's history"):
        transform("motion", np.zeros(len(OBS_NAMES)))


class CountsResets:
    """A stateful agent: PD's actions, and how many episodes it was told of."""

    def __init__(self) -> None:
        self.resets, self.pd = 0, make_agent("pd", "velocity")

    def reset(self) -> None:
        self.resets += 1

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.pd.predict(obs)


def test_the_runner_resets_a_stateful_agent_before_each_episode():
    from needle_gym.benchmark.backends import run_jobs
    from needle_gym.benchmark.jobs import make_jobs

    agent = CountsResets()
    jobs = make_jobs(agent, "default", 3, agent_name="counts",
                     env_overrides={"env": {"sensing": "oracle", "time_limit_s": 0.3}})  # fmt: skip
    run_jobs(jobs, "serial", progress=False)
    assert agent.resets == 3


def test_shipped_names_pick_the_policy_of_the_scenarios_control_mode(tmp_path, monkeypatch):
    assert is_shipped_name("ppo") and is_shipped_name("sac_force")
    assert not any(map(is_shipped_name, ("pd", "encoder_only", "ppo_fast", "sb3:x.zip")))
    monkeypatch.setenv("NEEDLE_GYM_MODELS_DIR", str(tmp_path))
    with pytest.raises(ValueError, match="no shipped policy ppo_velocity .*shipped: none"):
        shipped_policy("ppo", "velocity")
    # a tiny policy with features, trained on the force scenario, shipped as ppo_force
    cfg = TrainConfig(algo="ppo", total_timesteps=32, env={"scenario": "force", **SHORT},
                      eval={"episodes": 1}, hyperparams=TINY_PPO, features="relative",
                      normalize=True)  # fmt: skip
    path = train(cfg, tmp_path / "run")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["features"] == "relative" and meta["env"]["control_mode"] == "force"
    with pytest.raises(ValueError, match="not ppo_velocity"):
        ship(path, "ppo_velocity")
    with pytest.raises(ValueError, match="expected <algo>_<control_mode>"):
        ship(path, "ppo")
    shipped = ship(path, "ppo_force", extra={"note": "tiny"})
    shipped_meta = json.loads(shipped.with_suffix(".json").read_text())
    assert shipped == tmp_path / "ppo_force.zip" and shipped_meta["shipped_from"] == str(path)
    assert shipped_meta["note"] == "tiny" and shipped_meta["steps"] == meta["steps"]
    best = ship(path.with_name("best_model.zip"), "ppo_force")  # the run's whole wall time too
    run = json.loads(best.with_suffix(".json").read_text())["run"]
    assert run == {"steps": meta["steps"], "wall_time_s": meta["wall_time_s"]}
    assert (tmp_path / shipped_meta["vecnormalize"]).is_file()  # renamed with the policy
    assert shipped_names() == ["ppo_force"] and models_dir() == tmp_path
    agent = make_agent("ppo", "force")
    obs, _ = gym.make("NeedleInsert-v0", scenario="force").reset(seed=0)
    action, _ = agent.predict(obs)  # the raw observation: the agent applies its features
    assert action.shape == (1,) and action.dtype == np.float32
    # the shipped file's model, on the features and statistics of the run it was shipped from
    direct, _ = load(path)[0].model.predict(agent.prepare(obs), deterministic=True)
    np.testing.assert_array_equal(action, direct)
    with pytest.raises(ValueError, match="acts in force control"):
        make_agent("ppo_force", "velocity")
    with pytest.raises(ValueError, match="no shipped policy ppo_velocity"):
        make_agent("ppo", "velocity")


def test_a_mixture_draws_its_scenarios_from_its_seed():
    from needle_gym_agents.mixture import ScenarioMixture, make_training_env

    def scenarios(seed: int, weights=None) -> list[str]:
        env = ScenarioMixture(["default", "moving_target"], weights, medium="water")
        names = [env.reset(seed=seed)[1]["scenario"]] + [env.reset()[1]["scenario"]
                                                          for _ in range(7)]  # fmt: skip
        env.close()
        return names

    drawn = scenarios(1)
    assert drawn == scenarios(1) and set(drawn) == {"default", "moving_target"}
    assert scenarios(1, [0, 1]) == ["moving_target"] * 8
    env = make_training_env(scenario=["default", "moving_target"], scenario_weights=[1, 0])
    obs, info = env.reset(seed=0)
    assert info["scenario"] == "default" and env.observation_space.contains(obs)
    assert env.base_config.env.control_mode == "velocity"
    with pytest.raises(ValueError, match="mix control modes"):
        ScenarioMixture(["default", "force"])
    with pytest.raises(ValueError, match="scenario_weights"):
        ScenarioMixture(["default", "force"], [1.0])
    with pytest.raises(ValueError, match="needs a list of scenarios"):
        make_training_env(scenario="default", scenario_weights=[1])


def test_a_policy_trains_on_a_mixture_of_scenarios(tmp_path):
    cfg = TrainConfig(algo="ppo", total_timesteps=32, n_envs=1,
                      env={"scenario": ["default", "misaligned"], **SHORT},
                      eval={"episodes": 1}, hyperparams=TINY_PPO)  # fmt: skip
    model, meta = load(train(cfg, tmp_path))
    assert meta["scenario"] == ["default", "misaligned"] and meta["steps"] == 32
    assert meta["evaluation"]["episode_steps_mean"] <= 10


class _Constant:
    """A stand-in model that always predicts ``value``."""

    def __init__(self, value: float) -> None:
        self.value = value

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full((1,), self.value, np.float32), state


def test_a_residual_on_the_stateful_dwell_base_restarts_its_history_each_episode():
    from needle_gym_agents.residual import ResidualOnBase

    env = ResidualOnBase(gym.make("NeedleInsert-v0", medium="water",
                                  env={"sensing": "oracle"}), "dwell")  # fmt: skip
    env.reset(seed=1)
    for _ in range(5):
        env.step(np.zeros(1, np.float32))
    assert len(env.base.featurizer._along) == 5
    env.reset(seed=2)
    assert len(env.base.featurizer._along) == 0
    env.close()


def test_a_residual_policy_adds_its_correction_to_pd_and_clips():
    from needle_gym_agents.pd import PDAgent
    from needle_gym_agents.residual import ResidualOnBase
    from needle_gym_agents.sb3 import LoadedPolicy

    pd = PDAgent.from_config("velocity")
    obs, _ = gym.make("NeedleInsert-v0").reset(seed=0)
    base = float(pd.predict(obs)[0][0])
    assert 0 < base <= 1  # PD pushes toward the target
    for correction in (0.0, -0.25, -0.6, 5.0):
        policy = LoadedPolicy(_Constant(correction), base=pd)
        want = min(1.0, base + correction)
        assert float(policy.predict(obs)[0][0]) == pytest.approx(want, abs=1e-6)
    # the training wrapper drives the env with the same sum
    env = ResidualOnBase(gym.make("NeedleInsert-v0"), "pd")
    plain = gym.make("NeedleInsert-v0")
    env.reset(seed=0), plain.reset(seed=0)
    got = env.step(np.array([-0.25], np.float32))[0]
    want = plain.step(np.array([base - 0.25], np.float32))[0]
    np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="residual='mpc'"):
        TrainConfig(algo="ppo", total_timesteps=10, residual="mpc")


def test_a_scaled_residual_spans_its_share_of_the_action_range():
    from needle_gym_agents.pd import PDAgent
    from needle_gym_agents.residual import ResidualOnBase
    from needle_gym_agents.sb3 import LoadedPolicy

    pd = PDAgent.from_config("velocity")
    obs, _ = gym.make("NeedleInsert-v0").reset(seed=0)
    base = float(pd.predict(obs)[0][0])
    for correction in (-1.0, -0.3, 0.5):
        policy = LoadedPolicy(_Constant(correction), base=pd, residual_scale=0.1)
        assert float(policy.predict(obs)[0][0]) == pytest.approx(min(1.0, base + 0.1 * correction),
                                                                 abs=1e-6)  # fmt: skip
    env = ResidualOnBase(gym.make("NeedleInsert-v0"), "pd", scale=0.1)
    plain = gym.make("NeedleInsert-v0")
    env.reset(seed=0), plain.reset(seed=0)
    got = env.step(np.array([-1.0], np.float32))[0]
    np.testing.assert_array_equal(got, plain.step(np.array([base - 0.1], np.float32))[0])
    for bad in (0.0, 1.5, True, "0.1"):
        with pytest.raises(ValueError, match="residual_scale"):
            TrainConfig(algo="ppo", total_timesteps=10, residual="pd", residual_scale=bad)
    with pytest.raises(ValueError, match="residual_scale"):
        TrainConfig(algo="ppo", total_timesteps=10, residual="pd", residual_scale=0.5,
                    features="motion", imitate={"expert": "dwell"})  # fmt: skip


def test_a_trained_residual_policy_records_its_base_and_acts_on_it(tmp_path):
    cfg = TrainConfig(algo="ppo", total_timesteps=32, n_envs=1, env=SHORT, eval={"episodes": 1},
                      hyperparams=TINY_PPO, features="relative", residual="pd",
                      residual_scale=0.5)  # fmt: skip
    path = train(cfg, tmp_path)
    agent = make_agent(f"sb3:{path}", "velocity")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["residual"] == "pd" and meta["residual_scale"] == 0.5
    obs, _ = gym.make("NeedleInsert-v0", **SHORT).reset(seed=0)
    correction = agent.model.predict(agent.prepare(obs), deterministic=True)[0]
    pd_action = agent.base.predict(obs)[0]
    np.testing.assert_allclose(agent.predict(obs)[0],
                               np.clip(pd_action + 0.5 * correction, -1, 1))  # fmt: skip


def test_a_residual_on_the_mode_classical_base_keeps_the_gains_it_was_trained_on(
        tmp_path, monkeypatch):  # fmt: skip
    from needle_gym_agents.tuned import MIXTURES, load_tuned, pick

    target = MIXTURES["velocity"]
    controller = pick(target, "best_classical")
    trained_gains = load_tuned(target)["controllers"][controller]["gains"]
    cfg = TrainConfig(algo="ppo", total_timesteps=32, n_envs=1, env=SHORT, eval={"episodes": 1},
                      hyperparams=TINY_PPO, features="relative",
                      residual="mode_classical")  # fmt: skip
    path = train(cfg, tmp_path / "train")
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["residual_base"] == {"target": target, "controller": controller,
                                     "gains": trained_gains}  # fmt: skip
    # the tuned files change (a retuning): the shipped policy still corrects its own base
    retuned = tmp_path / "tuned"
    retuned.mkdir()
    data = load_tuned(target)
    data["controllers"][controller]["gains"] = {k: v * 2 for k, v in trained_gains.items()}
    (retuned / f"{target}.yaml").write_text(yaml.safe_dump(data))
    monkeypatch.setenv("NEEDLE_GYM_TUNED_DIR", str(retuned))
    agent = make_agent(f"sb3:{path}", "velocity")
    assert agent.base.gains.kp == pytest.approx(trained_gains["kp"])


def test_a_recurrent_policy_carries_its_lstm_state_through_an_episode_and_forgets_it(tmp_path):
    pytest.importorskip("sb3_contrib")
    cfg = TrainConfig(algo="recurrent_ppo", total_timesteps=32, n_envs=1, env=SHORT,
                      policy="MlpLstmPolicy", eval={"episodes": 1}, features="relative",
                      hyperparams={**TINY_PPO, "policy_kwargs":
                                                  {"lstm_hidden_size": 8, "log_std_init": 0.0}})
    path = train(cfg, tmp_path)
    agent = make_agent(f"sb3:{path}", "velocity")
    assert agent.recurrent and agent.stateful
    obs, _ = gym.make("NeedleInsert-v0", **SHORT).reset(seed=0)
    first = agent.predict(obs)[0]
    # the same observation again: the LSTM has moved on, so the action differs
    assert not np.array_equal(agent.predict(obs)[0], first)
    agent.reset()
    np.testing.assert_array_equal(agent.predict(obs)[0], first)


def test_an_off_policy_residual_starts_as_its_base():
    from stable_baselines3 import SAC

    from needle_gym_agents.trainer import start_as_the_base

    env = wrap_for_policy(gym.make("NeedleInsert-v0", **SHORT), "relative", "pd")
    obs = np.stack([env.reset(seed=s)[0] for s in range(8)])

    def corrections(model):
        return np.abs(model.predict(obs, deterministic=True)[0])

    kwargs = {"policy_kwargs": {"net_arch": [64, 64]}, "use_sde": True, "seed": 3}
    raw = SAC("MlpPolicy", env, **kwargs)
    assert corrections(raw).max() > 0.5  # a fresh actor's correction overrides PD's command
    model = SAC("MlpPolicy", env, **kwargs)
    start_as_the_base(model)
    assert corrections(model).max() < 0.05  # PD acts, nudged by a few per cent at most
    # plain SAC: its sampled corrections start small too, not only its mean
    plain = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [64, 64]}, seed=3)
    assert np.abs(plain.predict(obs, deterministic=False)[0]).max() > 0.2
    start_as_the_base(plain)
    assert np.abs(plain.predict(obs, deterministic=False)[0]).max() < 0.25
    assert corrections(plain).max() < 0.05
    env.close()


def test_evaluations_start_each_episode_afresh_for_a_policy_with_a_history(tmp_path):
    from needle_gym_agents.callbacks import run_episodes

    env = gym.make("NeedleInsert-v0", **SHORT)
    starts: list[int] = []
    row = run_episodes(lambda obs: np.zeros(1, np.float32), env, [0, 1, 2],
                       start=lambda: starts.append(1))  # fmt: skip
    assert len(starts) == 3 and row["episode_steps_mean"] > 0
    # a policy trained with the motion features on the dwell base: its evaluations, and
    # the benchmark's agent, forget each episode's history before the next
    cfg = TrainConfig(algo="ppo", total_timesteps=32, n_envs=1, env=SHORT, eval={"episodes": 2},
                      hyperparams=TINY_PPO, features="motion", residual="dwell")  # fmt: skip
    agent = make_agent(f"sb3:{train(cfg, tmp_path)}", "velocity")
    obs, _ = env.reset(seed=0)
    first = [agent.predict(obs)[0] for _ in range(3)]
    agent.reset()
    assert len(agent.featurizer._along) == 0 and len(agent.base.featurizer._along) == 0
    np.testing.assert_array_equal(agent.predict(obs)[0], first[0])


def shipped_seed_names() -> list[str]:
    """The shipped training seeds (``ppo_velocity_seed0``, ...): every policy the benchmark runs."""
    return [n for n in shipped_names() if SEED_FILE.fullmatch(n)["seed"] is not None]


@pytest.mark.parametrize("name", shipped_seed_names())
def test_a_shipped_seed_loads_by_name_acts_and_says_how_it_was_made(name, monkeypatch):
    monkeypatch.delenv("NEEDLE_GYM_MODELS_DIR", raising=False)
    parsed = SEED_FILE.fullmatch(name)
    kind, mode, seed = parsed["kind"], parsed["mode"], int(parsed["seed"])
    meta = json.loads((models_dir() / f"{name}.json").read_text())
    imitated = kind == "dagger"
    assert (meta["algo"], meta["env"]["control_mode"]) == ("ppo" if imitated else kind, mode)
    assert bool(meta.get("imitation")) == imitated
    # the queue's seed, and the config's whole step budget trained (not cut by the guard)
    assert meta["seed"] == meta["queue"]["seed"] == seed * 1000
    assert meta["queue"]["stopped_by"] == "steps"
    assert meta.get("run", meta)["steps"] >= meta["config"]["total_timesteps"]
    # the evaluation (in the image loop, tune seeds) is a count of successes in eval.episodes
    # episodes, with its Wilson interval
    ev, n = meta["evaluation"], meta["config"]["eval"]["episodes"]
    wins = round(ev["success_rate"] * n)
    assert ev["success_rate"] * n == pytest.approx(wins, abs=1e-9)
    assert (ev["success_ci95_low"], ev["success_ci95_high"]) == pytest.approx(
        wilson_interval(wins, n))
    agent = make_agent(f"{kind}:seed{seed}", mode)
    twin, _ = load(models_dir() / f"{name}.zip")  # the same file, loaded by its path
    if meta["residual"] == "mode_classical":  # the base it was trained on, whatever is tuned now
        assert twin.base.gains.kp == pytest.approx(meta["residual_base"]["gains"]["kp"])
    env = gym.make("NeedleInsert-v0", scenario="default", control_mode=mode)
    obs, _ = env.reset(seed=5)
    for _ in range(3):
        agent.reset()
        twin.reset()
        action, _ = agent.predict(obs)
        assert action.shape == (1,) and action.dtype == np.float32
        # the model's deterministic action on the policy's features (an LSTM from its first
        # state), for a residual policy scaled by its recorded share of the range and added to
        # its base's action, clipped to the action space
        own, _ = twin.model.predict(twin.prepare(obs), deterministic=True)
        base = 0.0 if twin.base is None else twin.base.predict(obs)[0]
        scale = meta.get("residual_scale", 1.0) if twin.base is not None else 1.0
        np.testing.assert_allclose(action, np.clip(base + scale * own, -1.0, 1.0), rtol=1e-6)
        obs, *_ = env.step(action)
    env.close()
