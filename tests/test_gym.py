"""The Gymnasium environment (deltaftc/gym): the API checker, the same episode as the Python engine
bit for bit, campaign draws on reset(seed), the ground truth in info, bad actions, termination,
vectorised use and rendering."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from helpers import assert_same_episode

gym = pytest.importorskip("gymnasium")

from deltaftc.controllers import REGISTRY  # noqa: E402
from deltaftc.controllers.hinf import HInf  # noqa: E402

import deltaftc.gym  # noqa: E402,F401 - registers the ids
from deltaftc.campaign.draws import draw_episode  # noqa: E402
from deltaftc.campaign.spec import load_campaign  # noqa: E402
from deltaftc.engine.episode import run_episode  # noqa: E402
from deltaftc.errors import ConfigError  # noqa: E402
from deltaftc.gym.env import DeltaFTCEnv  # noqa: E402
from deltaftc.scenario.scenario import load_scenario  # noqa: E402


def _check(env) -> None:
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # advice on unbounded boxes and unnormalised actions
        check_env(env.unwrapped, skip_render_check=True)


def test_the_registered_envs_pass_the_gymnasium_checker():
    ids = deltaftc.gym.env_ids()
    assert {"deltaftc/DeltaFTC-v1", "deltaftc/DeltaFTC-SensorFaults-v1", "deltaftc/DeltaFTC-CampaignPaper-v1"} <= set(
        ids
    )
    _check(gym.make("deltaftc/DeltaFTC-v1", duration=0.03))
    # a camera, the observer's estimates, a campaign's drawn episodes, residual mode
    env = gym.make("deltaftc/DeltaFTC-CampaignSensor-v1", duration=0.03, observe_estimates=True,
                   mode="residual", base_controller="hinf")  # fmt: skip
    assert {"p_cam", "qd_hat", "z_hat", "residual", "f_hat"} <= set(env.observation_space.spaces)
    _check(env)


@pytest.mark.parametrize("engine", ["compiled", "python"])
def test_residual_mode_with_a_zero_correction_is_the_engines_episode_bit_for_bit(engine):
    sc = dataclasses.replace(load_scenario("paper"), duration=1.8)  # the eq 48 fault from 1.5 s
    env = DeltaFTCEnv(sc, mode="residual", base_controller="ftc_hinf", max_error=None, engine=engine)
    obs, info = env.reset(seed=sc.seed)
    steps, total = 0, 0.0
    while True:
        obs, reward, terminated, truncated, info = env.step(np.zeros(3))
        steps, total = steps + 1, total + reward
        assert "fault" not in obs and "fault_force" not in obs  # the truth stays out of the observation
        if terminated or truncated:
            break
    assert truncated and not terminated and steps == 1800 and env.engine_used == engine
    ref = run_episode(sc, sc.with_controllers(["ftc_hinf"]).controllers[0], engine="python")
    got = env.episode_result()
    assert_same_episode(got, ref)
    m = info["episode"]["metrics"]
    assert m["detection_delay"] == pytest.approx(0.03, abs=1e-9) and m["isolated_channels"] == [2]
    # the reward is the documented one: -|e|/1 mm - 0.01 |tau_sat|^2 / (3 * 100^2), summed
    e = np.linalg.norm(ref["q"][1:] - ref["q_d"][1:], axis=1)
    eff = np.sum(ref["tau_sat"][:-1] ** 2, axis=1) / 3e4
    e_last = np.linalg.norm(env._stepper.e.plant.q - ref["q_d"][-1])
    expect = -np.sum(e / 1e-3) - 0.01 * np.sum(eff) - e_last / 1e-3 - 0.01 * np.sum(ref["tau_sat"][-1] ** 2) / 3e4
    assert total == pytest.approx(expect, rel=1e-9)


def test_the_ground_truth_is_in_info_and_follows_the_fault():
    env = DeltaFTCEnv("paper", duration=1.6, mode="residual", base_controller="hinf")
    env.reset(seed=0)
    seen = []
    while True:
        _, _, te, tr, info = env.step(np.zeros(3))
        seen.append((info["t"], info["fault_active"], info["fault_class"], info["fault_force"].copy()))
        if te or tr:
            break
    before = [s for s in seen if s[0] < 1.5 - 1e-9]
    after = [s for s in seen if s[0] >= 1.5 + 0.02]
    assert all(not s[1] and s[2] == "none" and not s[3].any() for s in before)
    assert all(s[1] and s[2] == "actuator" for s in after)
    assert max(abs(s[3][1]) for s in after) > 10.0  # the eq 48 force on channel 2 (N)
    r = env.episode_result()
    assert np.array_equal(np.array([s[3] for s in seen]), r["fault"])  # info's truth is the record's


def test_a_campaign_episode_is_drawn_deterministically_from_the_seed():
    spec = load_campaign("campaign_paper")
    env = DeltaFTCEnv(campaign="campaign_paper", duration=0.05, mode="residual", base_controller="ftc_hinf")
    o1, i1 = env.reset(seed=7)
    sc1 = env._stepper.e.scenario
    a = env.step(np.ones(3))
    o2, i2 = env.reset(seed=7)
    b = env.step(np.ones(3))
    assert i1["campaign_episode"] == i2["campaign_episode"] == 7
    for k in o1:
        assert np.array_equal(o1[k], o2[k]) and np.array_equal(a[0][k], b[0][k])
    drawn = draw_episode(spec, 7)["columns"]
    f = sc1.faults.actuator[0]
    assert f.type == drawn["fault_type"] and f.onset == drawn["fault_onset"] and sc1.seed == drawn["seed"]
    env.reset(seed=8)
    assert env._stepper.e.scenario.faults.actuator[0].onset != f.onset  # another episode, another draw


def test_bad_actions_and_bad_set_ups_are_refused_naming_the_cause():
    env = DeltaFTCEnv("paper", duration=0.05)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(3))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3,\).*got shape \(2,\)"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="non-finite slider forces on channel 2: nan"):
        env.step([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="channel 3: inf"):
        env.step([0.0, 0.0, np.inf])
    with pytest.raises(ValueError, match="sequence of 3 numbers"):
        env.step("push")
    with pytest.raises(ConfigError, match="unknown controller 'nope'"):
        DeltaFTCEnv("paper", mode="residual", base_controller="nope")
    with pytest.raises(ConfigError, match="needs a base_controller"):
        DeltaFTCEnv("paper", mode="residual")
    with pytest.raises(ConfigError, match="mode must be one of"):
        DeltaFTCEnv("paper", mode="torque")


def test_divergence_and_a_lock_terminate_the_episode():
    env = DeltaFTCEnv("paper", duration=1.0)  # no force: the platform falls
    env.reset(seed=0)
    for _ in range(1000):
        _, reward, te, tr, info = env.step(np.zeros(3))
        if te or tr:
            break
    assert te and not tr and info["episode"]["status"] == "diverged" and "max_error" in info["episode"]["reason"]
    assert info["error_norm"] < 0.05 < np.linalg.norm(env._stepper.e.plant.q - env._stepper.e.reference.q[env._k])
    lock = DeltaFTCEnv("locked_slider", duration=2.2, mode="residual", base_controller="hinf")
    lock.reset(seed=0)
    while True:
        _, _, te, tr, info = lock.step(np.zeros(3))
        if te or tr:
            break
    assert te and info["episode"]["status"] == "unrecoverable" and "slider 2 locked" in info["episode"]["reason"]
    assert info["t"] == pytest.approx(2.0) and lock.episode_result().n == 2001  # the lock's first period


class _Raises(HInf):
    name = "raises_at_10ms"
    law = None  # no compiled law: the Python stepper runs control()

    def control(self, t, est, ref, terms):
        if t >= 0.01:
            raise ZeroDivisionError("the plug-in's own bug")
        return np.asarray(terms.G) + 4000.0 * (np.asarray(ref.q) - est.q)


def test_a_base_controller_that_raises_ends_its_episode_as_error_with_the_traceback(monkeypatch):
    monkeypatch.setitem(REGISTRY, _Raises.name, _Raises)
    env = DeltaFTCEnv("paper", duration=0.1, mode="residual", base_controller=_Raises.name)
    env.reset(seed=0)
    for _ in range(100):
        _, _, te, tr, info = env.step(np.zeros(3))
        if te or tr:
            break
    assert te and info["episode"]["status"] == "error"
    assert "raised ZeroDivisionError: the plug-in's own bug" in info["episode"]["reason"]
    assert "Traceback" in info["traceback"] and "controller 'raises_at_10ms'" in info["episode"]["reason"]
    assert env.engine_used == "python"
    assert env.episode_result().n == 10  # the periods before the failing one
    env.reset(seed=0)  # the env itself goes on


def test_the_vector_form_steps_many_envs_at_once():
    venv = gym.make_vec("deltaftc/DeltaFTC-v1", num_envs=2, vectorization_mode="sync", duration=0.05,
                        mode="residual", base_controller="hinf")  # fmt: skip
    obs, _ = venv.reset(seed=[0, 1])
    assert obs["q"].shape == (2, 3)
    for _ in range(60):  # past the 50-period end: the vector env resets its members itself
        obs, reward, te, tr, info = venv.step(np.zeros((2, 3)))
    assert reward.shape == (2,) and np.all(np.isfinite(reward))
    assert not np.array_equal(obs["q"][0], obs["q"][1])  # two noise seeds
    venv.close()


@pytest.mark.gl
def test_rgb_array_rendering_uses_the_offscreen_renderer():
    env = DeltaFTCEnv("paper", duration=0.05, render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8 and frame.std() > 5.0
    env.close()


def test_sensor_faults_and_the_camera_step_alike_in_both_engines():
    sc = dataclasses.replace(load_scenario("sensor_faults"), duration=2.2)  # the encoder-2 bias at 2 s
    got = {}
    for engine in ("compiled", "python"):
        env = DeltaFTCEnv(sc, mode="residual", base_controller="hinf", engine=engine, observe_estimates=True)
        obs, _ = env.reset(seed=3)
        seen = [obs]
        while True:
            obs, _, te, tr, info = env.step(np.full(3, 0.5))
            seen.append(obs)
            if te or tr:
                break
        got[engine] = (env.episode_result(), seen, info)
    (rc, oc, ic), (rp, op, _) = got["compiled"], got["python"]
    assert_same_episode(rc, rp)
    assert all(np.array_equal(a[k], b[k]) for a, b in zip(oc, op, strict=True) for k in a)
    assert ic["fault_class"] == "sensor" and ic["fault_components"] == ["encoder 2"]
    assert any(e["class"] == "sensor" and e["channel"] == 2 for e in rc.events)  # the diagnosis saw it
    assert "p_cam" in oc[-1] and np.all(np.isfinite(oc[-1]["p_cam"]))


def _single_run(seed, actions, **kw):
    """One DeltaFTCEnv's episode(s) under the actions, reset as a NEXT_STEP vector member is."""
    env = DeltaFTCEnv(**kw)
    obs, _ = env.reset(seed=seed)
    out, ended = [], False
    for a in actions:
        if ended:  # the vector env's NEXT_STEP autoreset: this step returns the new episode's start
            gym.Env.reset(env, seed=None)
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
            ended = False
            continue
        obs, r, te, tr, info = env.step(a)
        out.append((obs, r, te, tr, info))
        ended = te or tr
    return out


@pytest.mark.parametrize("kw", [
    {"mode": "residual", "base_controller": "ftc_hinf", "duration": 0.08},
    {"mode": "direct", "duration": 0.3, "scenario": "sensor_faults"},  # falls: terminates with the penalty
])  # fmt: skip
def test_the_vector_env_is_n_single_envs_with_the_same_seeds(kw):
    from deltaftc.gym.vector import DeltaFTCVectorEnv

    n, steps = 3, 200
    rng = np.random.default_rng(7)
    acts = rng.uniform(-3.0, 3.0, (steps, n, 3)) if kw["mode"] == "residual" else np.zeros((steps, n, 3))
    venv = gym.make_vec("deltaftc/DeltaFTC-v1", num_envs=n, **kw)
    assert isinstance(venv, DeltaFTCVectorEnv)
    venv.reset(seed=[11, 12, 13])
    got = [venv.step(acts[j]) for j in range(steps)]
    venv.close()
    ends = 0
    for i in range(n):
        want = _single_run(11 + i, acts[:, i], **kw)
        # the same random generator for the autoreset's seed as the member's
        for j, (obs, r, te, tr, info) in enumerate(want):
            gobs, gr, gte, gtr, ginfo = got[j]
            for key in obs:
                np.testing.assert_array_equal(gobs[key][i], obs[key], err_msg=f"member {i} step {j} {key}")
            assert (gr[i], gte[i], gtr[i]) == (r, te, tr), f"member {i} step {j}"
            for key in ("t", "error_norm", "tau_sat", "fault_force", "termination_penalty", "detected"):
                np.testing.assert_array_equal(ginfo[key][i], info[key], err_msg=f"member {i} step {j} {key}")
            ends += te or tr
    assert ends >= n  # every member ended at least once and was reset by the vector env


def test_ending_early_never_scores_better_than_finishing():
    """A falling zero-force episode (terminated) against a PD policy that finishes: the return of
    the early end carries the worst possible continuation (docs/gym.md, "Reward")."""
    duration = 0.5
    env = DeltaFTCEnv("paper", duration=duration)
    obs, _ = env.reset(seed=0)
    total, k = 0.0, 0
    while True:
        obs, r, te, tr, info = env.step(np.zeros(3))
        total, k = total + r, k + 1
        if te or tr:
            break
    n = env._stepper.e.n
    assert te and info["termination_penalty"] == pytest.approx((n - k) * env.worst_step_reward)
    assert total < n * -40.0  # worse than an episode that tracks within 40 mm all the way

    pd = DeltaFTCEnv("paper", duration=duration)  # a joint PD with the model's gravity (tools/gym_example.py)
    obs, _ = pd.reset(seed=0)
    total_pd, prev = 0.0, None
    while True:
        q = obs["q"]
        qd = np.zeros(3) if prev is None else (q - prev) / 1e-3
        prev = q.copy()
        a = np.asarray(pd.robot.model_terms(q).G, float) + 4000.0 * (obs["q_ref"] - q) + 120.0 * (obs["qd_ref"] - qd)
        obs, r, te, tr, _ = pd.step(a)
        total_pd += r
        if te or tr:
            break
    assert tr and not te, "the PD policy finishes the episode"
    assert total < total_pd, (total, total_pd)


def test_ids_are_versioned_with_max_episode_steps_and_the_vector_entry_point():
    spec = gym.spec("deltaftc/DeltaFTC-v1")
    assert spec.max_episode_steps == int(round(load_scenario("paper").duration / 1e-3))
    assert spec.vector_entry_point is not None
    # Gymnasium names the registered version, in its warning and its error
    with pytest.warns(DeprecationWarning, match="v1"), pytest.raises(gym.error.Error, match="v1"):
        gym.make("deltaftc/DeltaFTC-v0")


def test_reset_info_has_the_keys_of_a_step_and_observations_lie_in_their_bounds():
    env = DeltaFTCEnv("sensor_faults", duration=0.05, observe_estimates=True)
    obs, info0 = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    obs, _, _, _, info1 = env.step(np.zeros(3))
    assert set(info0) == set(info1)
    assert env.observation_space.contains(obs)
    box = env.observation_space["tau_prev"]
    assert np.all(np.isfinite(box.low)) and np.all(box.high == env.scenario.saturation)
    assert np.all(np.isfinite(env.observation_space["q_ref"].low))


def test_vector_env_members_end_as_single_envs_across_autoresets_of_a_campaign(tmp_path):
    """Campaign mode draws a new episode at every autoreset (here: slider locks at drawn onsets and
    biases); each member's episodes end exactly where a single env's end, and an info handed out
    earlier never changes afterwards."""
    from deltaftc.resources import scenario_path

    spec = tmp_path / "locks.toml"
    spec.write_text(f"""
[campaign]
name = "lockmix"
scenario = "{scenario_path("paper")}"
episodes = 4
seed = 7
controllers = ["ftc_hinf"]
duration = 0.3

[draw]
variant = "realistic"
noise_seed = {{int = [0, 4294967295]}}

[draw.fault]
type = {{choice = ["locked", "bias"]}}
onset = {{uniform = [0.05, 0.25]}}
nu = {{loguniform = [5.0, 200.0]}}
channel = [1, 2, 3]
bias = {{uniform = [-5.0, 5.0]}}
""")
    from deltaftc.gym.vector import DeltaFTCVectorEnv

    kw = dict(campaign=str(spec), mode="residual", base_controller="ftc_hinf", max_error=None)
    v = DeltaFTCVectorEnv(num_envs=2, **kw)
    v.reset(seed=0)
    assert v._batch is not None
    ends: dict[int, list[tuple[int, bool, int]]] = {0: [], 1: []}
    steps = np.zeros(2, int)
    kept = []
    for _ in range(1500):
        _, _, te, tr, info = v.step(np.zeros((2, 3)))
        kept.append((info, info["fault_active"].copy(), info["fault_class"].copy()))
        steps += 1
        for i in range(2):
            if te[i] or tr[i]:
                ends[i].append((int(steps[i]), bool(te[i]), v.envs[i].episode_index))
                steps[i] = -1  # the next step is the autoreset
        if all(len(e) >= 2 for e in ends.values()):
            break
    for info, active, classes in kept:  # copy on write: nothing handed out changed later
        assert np.array_equal(info["fault_active"], active) and np.array_equal(info["fault_class"], classes)
    seen = {}
    for i in range(2):
        for n_steps, term, idx in ends[i]:
            if idx not in seen:
                env = DeltaFTCEnv(**kw)
                env.reset(options={"episode": idx})
                n = 0
                while True:
                    _, _, te1, tr1, _ = env.step(np.zeros(3))
                    n += 1
                    if te1 or tr1:
                        break
                seen[idx] = (n, bool(te1))
            assert (n_steps, term) == seen[idx], (i, idx)
    assert any(term for e in ends.values() for _, term, _ in e)  # a lock terminated some episode


def test_a_truncated_gym_episode_is_scored_over_what_ran():
    """A record read before its horizon while ok (a TimeLimit, max_episode_steps) is not held to the
    horizon: only an episode that stopped itself is."""
    from deltaftc.analysis.metrics import criteria, episode_metrics

    env = gym.make("deltaftc/DeltaFTC-v1", mode="residual", base_controller="ftc_hinf", max_episode_steps=300)
    env.reset(seed=0)
    for _ in range(300):
        _, _, te, tr, _ = env.step(np.zeros(3))
    assert tr and not te
    r = env.unwrapped.episode_result()
    m = episode_metrics(r)
    e = np.linalg.norm(r["q"] - r["q_d"], axis=1)
    assert r.n == 300 < r.horizon and m["status"] == "ok" and not m["criteria_held"]
    assert m["ITAE"] == criteria(r.t, e, r.dt)["ITAE"]
