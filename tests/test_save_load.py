"""SB3 save/load: the .zip round-trips, training resumes, replay buffers keep every task's data."""

from operator import attrgetter

import numpy as np
import pytest
import torch as th

from sb3_vib import VIBMetaSAC
from tests.conftest import tiny_model


def _obs_batch():
    return np.random.default_rng(0).normal(size=(5, 2)).astype(np.float32)


@pytest.mark.parametrize("with_env", [True, False])
def test_predictions_equal_after_load(tmp_path, trained_tiny, with_env):
    context = np.random.default_rng(1).normal(size=(10, 7)).astype(np.float32)
    obs = _obs_batch()
    trained_tiny.adapt(context)
    expected, _ = trained_tiny.predict(obs, deterministic=True)
    prior_expected = (trained_tiny.reset_latent(), trained_tiny.predict(obs, deterministic=True)[0])[1]
    trained_tiny.save(tmp_path / "model.zip")

    loaded = VIBMetaSAC.load(tmp_path / "model.zip", env="PointGoal-v0" if with_env else None)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], prior_expected)
    loaded.adapt(context)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], expected)
    # Loading for evaluation never allocates the training buffers
    assert loaded.replay_buffer is None or not loaded.replay_buffer.allocated


def test_every_optimizer_is_saved(tmp_path, trained_tiny):
    trained_tiny.save(tmp_path / "model.zip")
    loaded = VIBMetaSAC.load(tmp_path / "model.zip")
    for name in ("actor.optimizer", "critic.optimizer", "policy.value_optimizer", "policy.encoder_optimizer"):
        original = attrgetter(name)(trained_tiny).state_dict()["state"]
        restored = attrgetter(name)(loaded).state_dict()["state"]
        assert original and original.keys() == restored.keys(), name
        for key in original:
            assert th.equal(original[key]["exp_avg"], restored[key]["exp_avg"]), name


def test_auto_temperatures_round_trip(tmp_path):
    model = tiny_model(ent_coef="auto_0.5", target_kl=1.0)
    model.learn(200)
    model.save(tmp_path / "model.zip")
    loaded = VIBMetaSAC.load(tmp_path / "model.zip")
    assert th.equal(loaded.log_ent_coef, model.log_ent_coef)
    assert th.equal(loaded.log_kl_weight, model.log_kl_weight)
    assert loaded.kl_weight_optimizer.state_dict()["state"]


def test_training_continues_after_load_with_replay_buffer(tmp_path, trained_tiny):
    trained_tiny.save(tmp_path / "model.zip")
    trained_tiny.save_replay_buffer(tmp_path / "buffer.pkl")
    loaded = VIBMetaSAC.load(tmp_path / "model.zip", env="PointGoal-v0")
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    original, restored = trained_tiny.replay_buffer, loaded.replay_buffer
    np.testing.assert_array_equal(restored.sizes, original.sizes)
    np.testing.assert_array_equal(restored.context_sizes, original.context_sizes)
    ids = np.arange(original.n_tasks)
    for field in ("observations", "actions", "rewards", "next_observations", "dones"):
        for t in ids:
            n = original.sizes[t]
            np.testing.assert_array_equal(restored._arrays[field][t, :n], original._arrays[field][t, :n])
    before = {k: v.clone() for k, v in loaded.policy.state_dict().items()}
    updates = loaded._n_updates
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded._n_updates > updates
    assert any(not th.equal(before[k], v) for k, v in loaded.policy.state_dict().items())


def test_saved_buffer_holds_only_stored_transitions(tmp_path):
    model = tiny_model(buffer_size=50_000)
    model.learn(300)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    stored = model.replay_buffer.nbytes()
    assert (tmp_path / "buffer.pkl").stat().st_size < 2 * stored + 100_000
