"""Tests of the comparison baselines (sb3_vib.baselines): inner step, meta-gradients, trust region, ProMP, RL2."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.func import functional_call, hessian, jacrev

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib.baselines import MAMLTRPO, ProMP, TaskSampler
from sb3_vib.baselines.meta import MetaBatch, MetaPolicyGradient
from sb3_vib.baselines.policy import GaussianMLPPolicy, LinearFeatureBaseline, Params, gaussian_log_prob
from sb3_vib.baselines.sampler import TaskBatch
from tests.test_collection import EpisodeTaskEnv


def _toy_learner(cls: type[MetaPolicyGradient], obs_dim: int, action_dim: int, **kwargs) -> MetaPolicyGradient:
    """A learner on a sampler stand-in (the toy problems below make their own samples), linear-Gaussian policy."""
    stub = SimpleNamespace(env=SimpleNamespace(obs_dim=obs_dim, action_dim=action_dim), tasks_per_batch=1)
    return cls(stub, hidden_sizes=(), **kwargs)  # type: ignore[arg-type]


def _batch(policy: GaussianMLPPolicy, params: Params, obs: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor):
    with torch.no_grad():
        mean, log_std = (t.clone() for t in policy.mean_log_std(obs, params))
    return TaskBatch(obs, actions, adv, gaussian_log_prob(mean, log_std, actions), mean, log_std)


def _sample(policy: GaussianMLPPolicy, params: Params, obs: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    with torch.no_grad():
        mean, log_std = policy.mean_log_std(obs, params)
        return mean + torch.randn(mean.shape, generator=gen) * log_std.exp()


# --- 1-step linear-Gaussian toy: s uniform on STATES, a ~ N(w s + b, sigma^2), r = -(a - g(s))^2, g(s) = s + 0.5
STATES = torch.tensor([-1.0, 0.5, 1.0])


def _toy_reward(obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    return -(actions[:, 0] - (obs[:, 0] + 0.5)).pow(2)


def _exact_return(w: torch.Tensor, b: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    return -((w * STATES.double() + b - STATES.double() - 0.5).pow(2) + torch.exp(2 * log_std)).mean()


def _exact_meta_objective(theta: torch.Tensor, lr: float) -> torch.Tensor:
    """``J(theta + lr * grad J(theta))`` in closed form (theta = [w, b, log_std], float64)."""
    theta = theta.clone().requires_grad_(True)
    grad = torch.autograd.grad(_exact_return(*theta), theta, create_graph=True)[0]
    return _exact_return(*(theta + lr * grad))


def _toy_meta_batch(learner: MetaPolicyGradient, n: int, seed: int) -> MetaBatch:
    gen = torch.Generator().manual_seed(seed)
    policy, params = learner.policy, learner.policy.params()

    def task_batch(p: Params) -> TaskBatch:
        obs = STATES[torch.randint(len(STATES), (n,), generator=gen)][:, None]
        actions = _sample(policy, p, obs, gen)
        rewards = _toy_reward(obs, actions)
        return _batch(policy, p, obs, actions, rewards - rewards.mean())

    pre = task_batch(params)
    adapted = learner.adapt([pre], create_graph=False)[0]
    return MetaBatch([pre], [task_batch(adapted)], 0.0, 0.0)


def _set_toy_params(learner: MetaPolicyGradient, theta: list[float]) -> None:
    with torch.no_grad():
        learner.policy.mean_net[0].weight.fill_(theta[0])
        learner.policy.mean_net[0].bias.fill_(theta[1])
        learner.policy.log_std.fill_(theta[2])


def _toy_meta_gradient(learner: MetaPolicyGradient, n: int, seed: int) -> np.ndarray:
    batch = _toy_meta_batch(learner, n, seed)
    objective = -learner.outer_loss(batch) if isinstance(learner, MAMLTRPO) else learner.objective(batch)[0]
    params = learner.policy.params()
    grads = dict(zip(params, torch.autograd.grad(objective, list(params.values())), strict=True))
    return torch.cat([grads[k].reshape(-1) for k in ("mean_net.0.weight", "mean_net.0.bias", "log_std")]).numpy()


def test_lvc_meta_gradient_matches_finite_differences_and_log_likelihood_does_not():
    theta, lr, eps = [0.3, -0.2, float(np.log(0.8))], 0.2, 1e-5
    exact = np.array(
        [
            float(
                (
                    _exact_meta_objective(torch.tensor(theta, dtype=torch.float64) + eps * e, lr)
                    - _exact_meta_objective(torch.tensor(theta, dtype=torch.float64) - eps * e, lr)
                ).detach()
            )
            / (2 * eps)
            for e in torch.eye(3, dtype=torch.float64)
        ]
    )
    errors = {}
    for cls, kind in ((ProMP, "likelihood_ratio"), (MAMLTRPO, "log_likelihood")):
        learner = _toy_learner(cls, 1, 1, inner_lr=lr, inner_kind=kind)
        _set_toy_params(learner, theta)
        estimate = _toy_meta_gradient(learner, n=400_000, seed=0)
        errors[kind] = np.linalg.norm(estimate - exact) / np.linalg.norm(exact)
    assert errors["likelihood_ratio"] < 0.05, errors
    assert errors["log_likelihood"] > 3 * errors["likelihood_ratio"], errors  # MAML's surrogate is biased here


def _flat_per_sample(policy: GaussianMLPPolicy, params: Params):
    """Per-sample ``grad log pi`` and ``hess log pi`` in the flat parameter vector."""
    names, shapes = list(params), [p.shape for p in params.values()]
    sizes = [p.numel() for p in params.values()]
    flat = torch.cat([p.detach().reshape(-1) for p in params.values()])

    def log_prob(vec: torch.Tensor, o: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        chunks = [c.reshape(s) for c, s in zip(torch.split(vec, sizes), shapes, strict=True)]
        pieces = dict(zip(names, chunks, strict=True))
        mean, log_std = functional_call(policy, pieces, (o[None],))
        return gaussian_log_prob(mean, log_std, a[None])[0]

    def grads(obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return torch.stack([jacrev(log_prob)(flat, o, a) for o, a in zip(obs, actions, strict=True)])

    def hessians(obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return torch.stack([hessian(log_prob)(flat, o, a) for o, a in zip(obs, actions, strict=True)])

    return grads, hessians


@pytest.mark.parametrize("cls", [ProMP, MAMLTRPO])
def test_meta_gradient_has_the_form_the_promp_paper_states(cls):
    """d/dtheta J_post(theta') = (I + lr H) grad J_post(theta'), H = mean((hess log pi + g g^T) A) for LVC (ProMP),
    mean(hess log pi A) for MAML's log-likelihood surrogate (Rothfuss et al. 2019, Sec. 4)."""
    torch.manual_seed(0)
    lr = 0.5
    learner = _toy_learner(cls, 2, 2, inner_lr=lr)
    policy, params = learner.policy, learner.policy.params()
    gen = torch.Generator().manual_seed(1)
    obs, obs_post = torch.randn(64, 2, generator=gen), torch.randn(64, 2, generator=gen)
    adv, adv_post = torch.randn(64, generator=gen), torch.randn(64, generator=gen)
    pre = _batch(policy, params, obs, _sample(policy, params, obs, gen), adv)
    adapted = learner.adapt([pre], create_graph=False)[0]
    post = _batch(policy, adapted, obs_post, _sample(policy, adapted, obs_post, gen), adv_post)
    batch = MetaBatch([pre], [post], 0.0, 0.0)
    objective = -learner.outer_loss(batch) if cls is MAMLTRPO else learner.objective(batch)[0]
    autograd = torch.cat([g.reshape(-1) for g in torch.autograd.grad(objective, list(params.values()))])

    grads, hessians = _flat_per_sample(policy, params)
    post_grads, _ = _flat_per_sample(policy, adapted)
    g_post = (post_grads(post.obs, post.actions) * adv_post[:, None]).mean(0)
    g_pre, h_pre = grads(pre.obs, pre.actions), hessians(pre.obs, pre.actions)
    curvature = h_pre + (g_pre[:, :, None] * g_pre[:, None, :] if cls is ProMP else 0.0)
    h = (curvature * adv[:, None, None]).mean(0)
    stated = g_post + lr * h @ g_post
    torch.testing.assert_close(autograd, stated, rtol=1e-4, atol=1e-5)


def _pointgoal_learner(cls: type[MetaPolicyGradient], n_tasks: int = 4, episodes: int = 10, **kwargs):
    return cls(TaskSampler("PointGoal-v0", n_tasks, episodes, seed=0), seed=0, **kwargs)


class RandomLengthTaskEnv(EpisodeTaskEnv):
    """Episodes that terminate after 2 to 11 steps (drawn at reset), counting every step taken."""

    def __init__(self):
        super().__init__()
        self.steps_taken = 0

    def reset(self, *, seed=None, options=None):
        out = super().reset(seed=seed)
        self.length = int(self.np_random.integers(2, 12))
        return out

    def step(self, action):
        self.steps_taken += 1
        return super().step(action)


def test_sampler_steps_only_the_sub_envs_inside_their_episode():
    """Early termination: each sub-env steps exactly its episode (no auto-reset episodes run on while others
    finish), the mask marks exactly those steps, and only they count as env steps."""
    gym.register("Sb3VibTestRandomLength-v0", entry_point=RandomLengthTaskEnv, max_episode_steps=15)
    try:
        sampler = TaskSampler("Sb3VibTestRandomLength-v0", 3, 4, n_train_tasks=3, n_test_tasks=1, seed=0)
        policy = GaussianMLPPolicy(2, 2, hidden_sizes=(4,))
        for _ in range(2):
            episodes = sampler.sample(policy, sampler.train_task_ids)
        envs = [env.unwrapped for env in sampler._venv.envs]
        lengths = np.concatenate([e.mask.sum(0) for e in episodes])
        np.testing.assert_array_equal(lengths, [env.length for env in envs])
        assert len(set(lengths.tolist())) > 1 and sum(env.steps_taken for env in envs) == sampler.total_env_steps
        for e in episodes:  # a prefix of the time axis; no reward recorded after an episode's end
            assert (e.mask[:-1] >= e.mask[1:]).all() and (e.rewards[~e.mask] == 0).all()
    finally:
        gym.registry.pop("Sb3VibTestRandomLength-v0")


class RecordingTaskEnv(EpisodeTaskEnv):
    """Records every action the env receives; its bounds are ``[low, high]`` per coordinate."""

    def __init__(self, low=(-1.0, -1.0), high=(1.0, 1.0)):
        super().__init__()
        self.action_space = gym.spaces.Box(np.array(low, np.float32), np.array(high, np.float32))
        self.received: list[np.ndarray] = []

    def step(self, action):
        self.received.append(np.array(action))
        return super().step(action)


@pytest.mark.parametrize(("low", "high"), [((-1.0, -1.0), (1.0, 1.0)), ((0.0, -0.4), (4.0, 0.4))])
def test_a_fresh_baseline_policy_acts_in_env_units_as_promps_normalize(low, high):
    """ProMP's run scripts act through rllab's normalize(env) (scale 10): a fresh policy (mean ~0, std 1) reaches the
    env centred in its bounds with std 0.1 of their half-width (0.1 on [-1, 1]), and nothing is clipped. Without
    the normalisation (action_scale=None) the same policy's std is 1 in env units, clipped at the bounds."""
    gym.register(
        "Sb3VibTestRecording-v0", entry_point=RecordingTaskEnv, kwargs={"low": low, "high": high}, max_episode_steps=50
    )
    try:
        received = {}
        for scale in (10.0, None):
            sampler = TaskSampler(
                "Sb3VibTestRecording-v0", 2, 20, n_train_tasks=2, n_test_tasks=1, seed=0, action_scale=scale
            )
            torch.manual_seed(0)
            policy = GaussianMLPPolicy(2, 2, hidden_sizes=(4,))
            with torch.no_grad():
                policy.mean_net[-1].weight.zero_()
                policy.mean_net[-1].bias.zero_()  # mean exactly 0: the spread is the std alone
            sampler.sample(policy, sampler.train_task_ids)
            received[scale] = np.concatenate([env.unwrapped.received for env in sampler._venv.envs])
        lo, hi = np.array(low, np.float32), np.array(high, np.float32)
        half = (hi - lo) / 2
        normalized = received[10.0]
        assert len(normalized) == 2 * 20 * 50
        np.testing.assert_allclose(normalized.mean(0), lo + half, atol=0.01 * half.max())
        np.testing.assert_allclose(normalized.std(0), 0.1 * half, rtol=0.05)
        assert ((normalized > lo) & (normalized < hi)).all()  # 10 std from the bounds: never clipped
        raw = received[None]
        assert (raw >= lo).all() and (raw <= hi).all() and np.isclose(raw, hi).any()  # clipped at the bounds
    finally:
        gym.registry.pop("Sb3VibTestRecording-v0")


def test_sampler_refuses_a_scale_it_cannot_apply():
    with pytest.raises(ValueError, match="action_scale must be > 0"):
        TaskSampler("PointGoal-v0", 1, 1, action_scale=0.0)


def test_linear_feature_baseline_is_the_damped_least_squares_fit_when_features_outnumber_steps():
    """As on HumanoidDir (348-dim observations, 700 features, a few hundred steps a task, always-zero entries):
    the Cholesky solve gives the predictions of the damped normal equations solved by lstsq, and a Gram matrix
    that is not positive definite for any damping leaves the baseline unfitted (zeros), not NaN."""
    rng = np.random.default_rng(0)
    obs, mask = rng.normal(size=(30, 6, 100)), np.ones((30, 6), bool)
    obs[..., :5], mask[20:, :3] = 0.0, False  # always-zero entries; 3 episodes end early: 150 steps, 204 features
    returns = rng.normal(size=(30, 6)) * mask
    baseline = LinearFeatureBaseline()
    baseline.fit(obs, returns, mask)
    feats = LinearFeatureBaseline.features(obs)[mask]
    damped = feats.T @ feats + baseline.reg_coeff * np.eye(feats.shape[1])
    reference = np.linalg.lstsq(damped, feats.T @ returns[mask], rcond=None)[0]
    np.testing.assert_allclose(baseline.predict(obs)[mask], feats @ reference, atol=1e-6)
    assert np.abs(baseline.predict(obs)[mask] - returns[mask]).mean() < np.abs(returns[mask]).mean()  # it fits
    negative = LinearFeatureBaseline(reg_coeff=-1e6)  # gram - 1e6 I, ..., gram - 1e10 I: never positive definite
    negative.fit(obs, returns, mask)
    assert negative.coeffs is None and (negative.predict(obs) == 0).all()


@pytest.mark.parametrize("kind", ["log_likelihood", "likelihood_ratio"])
def test_inner_step_improves_pointgoal_return_on_average(kind):
    learner = _pointgoal_learner(MAMLTRPO, n_tasks=8, episodes=20, inner_kind=kind)
    batch = learner.sample_adapted(learner.sampler.train_task_ids[:8])
    # acting through ProMP's normalize (scale 10) one inner step of 0.1 moves the point 10x less than without it:
    # +0.35 to +0.55 over seeds 0-4 (+1.9 without the normalisation); a step of 0 gives -0.09, the sampling noise
    assert batch.post_return > batch.pre_return + 0.2, (batch.pre_return, batch.post_return)


@pytest.mark.parametrize("max_kl", [1e-3, 1e-2])
def test_trpo_step_meets_its_kl_bound_and_improves_the_surrogate(max_kl):
    learner = _pointgoal_learner(MAMLTRPO, max_kl=max_kl)
    batch = learner.sample_adapted(learner.sampler.train_task_ids[:4])
    before = {k: v.detach().clone() for k, v in learner.policy.params().items()}
    loss_before = float(learner.outer_loss(batch).detach())
    learner.outer_update(batch)
    kl_after = float(learner.outer_kl(batch).detach())
    assert 0.0 < kl_after <= max_kl
    assert float(learner.outer_loss(batch).detach()) < loss_before
    assert any(not torch.equal(before[k], v) for k, v in learner.policy.params().items())


def test_promp_steps_improve_its_objective_and_keep_the_pre_update_policy_close():
    learner = _pointgoal_learner(ProMP)
    batch = learner.sample_adapted(learner.sampler.train_task_ids[:4])
    info = learner.outer_update(batch)
    assert info["objective_last"] > info["objective_first"]
    assert 0.0 < info["inner_kl"] < 0.1


# --- RL2


def _trial_env(episodes: int = 3, seed: int = 0):
    from sb3_vib.baselines.rl2 import make_trial_env, task_split

    train, _ = task_split("PointGoal-v0")
    return make_trial_env("PointGoal-v0", train, episodes, seed=seed)


def test_rl2_trial_is_one_episode_of_one_task_with_previous_action_reward_and_done_observed():
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: _trial_env(episodes=3)])
    env = venv.envs[0]
    venv.seed(0)
    venv.reset()
    dones, tasks, inner_flags = [], [], []
    for _ in range(2 * 60):
        action = np.full((1, 2), 0.5, np.float32)
        obs, rewards, done, _ = venv.step(action)
        dones.append(bool(done[0]))
        tasks.append(tuple(env.unwrapped.get_task()["goal"]))
        if not done[0]:
            np.testing.assert_allclose(obs[0, 2:4], action[0])  # previous action
            np.testing.assert_allclose(obs[0, 4], rewards[0], rtol=1e-6)  # previous reward
            inner_flags.append(bool(obs[0, 5]))
    assert np.flatnonzero(dones).tolist() == [59, 119]  # the learner sees one done per trial of 3 x 20 steps
    assert [i for i, f in enumerate(inner_flags) if f] == [19, 39, 78, 98]  # inner episode ends, as observed
    assert len(set(tasks[:59])) == 1 and len(set(tasks[60:119])) == 1  # one task a trial
    assert tasks[0] != tasks[60]  # a new task for the next trial


def test_rl2_hidden_state_carries_within_a_trial_and_resets_between_tasks():
    from sb3_contrib import RecurrentPPO

    from sb3_vib.baselines.rl2 import evaluate_rl2

    env = _trial_env(episodes=2)
    model = RecurrentPPO("MlpLstmPolicy", env, n_steps=40, seed=0, policy_kwargs={"lstm_hidden_size": 8})
    result = evaluate_rl2(model, env, env.tasks[:2])
    for starts in result.episode_starts:  # the state is reset only at the first step of each task's trial
        assert starts == [True] + [False] * 39
    assert all(len(r) == 2 for r in result.episode_returns)

    obs, _ = env.reset(options={"task": env.tasks[0]})
    state, start = None, np.ones(1, bool)
    for _ in range(20):  # the first episode, carrying the hidden state
        _, state = model.predict(obs[None], state=state, episode_start=start, deterministic=True)
        obs, *_ = env.step(np.zeros(2, np.float32))
        start = np.zeros(1, bool)
    carried, _ = model.predict(obs[None], state=state, episode_start=start, deterministic=True)
    fresh, _ = model.predict(obs[None], state=state, episode_start=np.ones(1, bool), deterministic=True)
    zero, _ = model.predict(obs[None], state=None, episode_start=np.ones(1, bool), deterministic=True)
    assert not np.allclose(carried, fresh)  # the second episode acts on what the first left in the state
    np.testing.assert_allclose(fresh, zero)  # a new trial starts from the zero state


def test_rl2_policy_runs_each_sequence_in_one_lstm_call_with_the_outputs_and_gradients_of_sb3_contribs_loop(
    monkeypatch,
):
    from sb3_contrib import RecurrentPPO
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_vib.baselines.rl2 import RL2LstmPolicy

    # trials of 2 x 20 steps, rollouts of 50 per env: sequences begin at trial starts and at the rollout's start
    venv = DummyVecEnv([lambda s=s: _trial_env(episodes=2, seed=s) for s in range(2)])
    kwargs = {"lstm_hidden_size": 8, "net_arch": [16]}
    model = RecurrentPPO(RL2LstmPolicy, venv, n_steps=50, batch_size=100, n_epochs=1, seed=0, policy_kwargs=kwargs)
    model.learn(100)
    batch = next(model.rollout_buffer.get(100))
    length = batch.episode_starts.numel() // batch.lstm_states.pi[0].shape[1]
    starts = batch.episode_starts.reshape(-1, length)
    assert starts[:, 0].any() and not starts[:, 0].all() and not starts[:, 1:].any()  # reset and carried states

    def outputs_and_gradients() -> list[torch.Tensor]:
        model.policy.zero_grad()
        values, log_prob, entropy = model.policy.evaluate_actions(
            batch.observations, batch.actions, batch.lstm_states, batch.episode_starts
        )
        (values.sum() + log_prob.sum() + entropy.sum()).backward()
        return [values, log_prob] + [p.grad.clone() for p in model.policy.parameters() if p.grad is not None]

    calls = []
    model.policy.lstm_actor.register_forward_hook(lambda *_: calls.append(1))
    fast = outputs_and_gradients()
    fast_calls = len(calls)
    loop = RecurrentActorCriticPolicy._process_sequence
    monkeypatch.setattr(RL2LstmPolicy, "_process_sequence", staticmethod(loop))
    stepwise = outputs_and_gradients()
    assert (fast_calls, len(calls) - fast_calls) == (1, length)  # one call for the batch, against one per step
    assert len(fast) == len(stepwise) > 2
    for a, b in zip(fast, stepwise, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_rl2_meta_test_acts_on_the_observations_as_normalized_in_training():
    from sb3_vib.baselines.rl2 import evaluate_rl2

    seen, raw = [], []

    class Recorder:  # stands in for RecurrentPPO: records what it is given
        def predict(self, obs, state, episode_start, deterministic):
            seen.append(obs.copy())
            return np.zeros((1, 2), np.float32), state

    env = _trial_env(episodes=2)
    evaluate_rl2(Recorder(), env, env.tasks[:1], normalize_obs=lambda o: raw.append(o.copy()) or (o - 1.0) / 2.0)
    assert len(seen) == len(raw) == 40 and raw[0].shape == (1, env.observation_space.shape[0])
    np.testing.assert_allclose(np.concatenate(seen), (np.concatenate(raw) - 1.0) / 2.0)


@pytest.mark.parametrize("n_train_tasks", [2, 8])
def test_a_meta_iteration_samples_a_full_meta_batch_repeating_tasks_only_where_the_family_has_too_few(
    monkeypatch, n_train_tasks
):
    """As the original's ``sample_tasks`` (AntFwdBack's two directions fill 40 slots): the meta-batch is its size
    on every family; distinct tasks where there are enough of them."""
    sampler = TaskSampler("PointGoal-v0", 4, 2, n_train_tasks=n_train_tasks, n_test_tasks=2, seed=0)
    learner = ProMP(sampler, seed=0)
    drawn = []

    def record(task_ids):
        drawn.append(np.asarray(task_ids))
        raise StopIteration

    monkeypatch.setattr(learner, "sample_adapted", record)
    for _ in range(20):
        with pytest.raises(StopIteration):
            learner.train_iteration()
    train = set(sampler.train_task_ids.tolist())
    assert all(len(ids) == 4 and set(ids.tolist()) <= train for ids in drawn)
    if n_train_tasks >= 4:
        assert all(len(set(ids.tolist())) == 4 for ids in drawn)
    else:
        assert set(np.concatenate(drawn).tolist()) == train and any(len(set(ids.tolist())) < 4 for ids in drawn)
