"""RL2's update on one rollout: train() time of the one-call LSTM path against sb3-contrib's step-by-step path,
and the policy's share of PPO's clipped gradient with raw against normalized rewards.

    python benchmarks/rl2_check.py [--env HalfCheetahVel-v0] [--rounds 2]

Both parts build RL2 as ``benchmarks/table3.py --method RL2`` does (``table3_rl2.make_rl2``) and collect one rollout
(``RL2_N_ENVS`` trials) with the freshly initialised policy.

- Speed: ``train()`` on that rollout from the same parameters, once with :class:`RL2LstmPolicy`'s one-call path and
  once with sb3-contrib's ``_process_sequence`` (the stock ``MlpLstmPolicy``), interleaved ``--rounds`` times. That
  both compute the same outputs and gradients is tested (tests/test_baselines.py), not measured here.
- Gradients: on the rollout's first minibatch, the norm of the gradient of PPO's clipped policy loss and of its
  value loss (times ``vf_coef``), and the factor by which PPO's clipping of the joint norm (``max_grad_norm``)
  scales the policy's gradient; with the raw rewards and with ``VecNormalize``'s.

Writes ``benchmarks/results/rl2_check.md`` with the command, machine and date.
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

import torch
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

import sb3_vib  # noqa: F401  (registers the env ids)
from sb3_vib.baselines.rl2 import RL2LstmPolicy, task_split

sys.path.insert(0, str(Path(__file__).parent))
from table3_record import run_metadata
from table3_rl2 import RL2_N_ENVS, make_rl2

ONE_CALL = RL2LstmPolicy.__dict__["_process_sequence"]  # the staticmethod itself
STEPWISE = staticmethod(RecurrentActorCriticPolicy._process_sequence)


def collected(env_id: str, normalize: bool, seed: int = 0) -> RecurrentPPO:
    """An RL2 model that has collected one rollout (not trained on it)."""
    train, _ = task_split(env_id)
    model, _, _ = make_rl2(env_id, train, episodes=2, seed=seed, normalize=normalize)
    _, callback = model._setup_learn(model.n_steps * RL2_N_ENVS)
    model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    return model


def timed_train(model: RecurrentPPO, path: staticmethod) -> float:
    """Seconds of one ``train()`` of ``model`` with ``path`` as the LSTM's sequence pass; the model's parameters
    and Adam's state are restored after it."""
    before = copy.deepcopy((model.policy.state_dict(), model.policy.optimizer.state_dict()))
    RL2LstmPolicy._process_sequence = path
    try:
        start = time.perf_counter()
        model.train()
        return time.perf_counter() - start
    finally:
        RL2LstmPolicy._process_sequence = ONE_CALL
        model.policy.load_state_dict(before[0])
        model.policy.optimizer.load_state_dict(before[1])


def gradient_norms(model: RecurrentPPO) -> dict[str, float]:
    """PPO's two gradient norms on the rollout's first minibatch and the clip's scale of the policy's gradient.

    The two losses are those of ``RecurrentPPO.train()`` (normalized advantages, clipped ratio, ``vf_coef`` x MSE,
    no value clipping by default), written out here because sb3-contrib computes them only inside ``train()``."""
    data = next(model.rollout_buffer.get(model.batch_size))
    mask = data.mask > 1e-8
    values, log_prob, _ = model.policy.evaluate_actions(
        data.observations, data.actions, data.lstm_states, data.episode_starts
    )
    adv = (data.advantages - data.advantages[mask].mean()) / (data.advantages[mask].std() + 1e-8)
    ratio = torch.exp(log_prob - data.old_log_prob)
    clip = model.clip_range(1.0)
    policy_loss = -torch.mean(torch.min(adv * ratio, adv * torch.clamp(ratio, 1 - clip, 1 + clip))[mask])
    value_loss = model.vf_coef * torch.mean(((data.returns - values.flatten()) ** 2)[mask])
    params = list(model.policy.parameters())

    def norm(loss: torch.Tensor) -> float:
        grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
        return float(torch.sqrt(sum((g**2).sum() for g in grads if g is not None)))

    total = norm(policy_loss + value_loss)
    return {
        "policy": norm(policy_loss),
        "value": norm(value_loss),
        "scale": min(1.0, model.max_grad_norm / total),
        "returns": float(data.returns[mask].abs().mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="HalfCheetahVel-v0")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "rl2_check.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    meta = run_metadata()
    model = collected(args.env, normalize=True)
    times: dict[str, list[float]] = {"one call": [], "step by step": []}
    for _ in range(args.rounds):
        times["one call"].append(timed_train(model, ONE_CALL))
        times["step by step"].append(timed_train(model, STEPWISE))
    norms = {"raw rewards": gradient_norms(collected(args.env, normalize=False)), "VecNormalize": gradient_norms(model)}

    rollout = model.n_steps * RL2_N_ENVS
    lines = [
        f"# RL2's update on one {args.env} rollout: LSTM path and gradient scale",
        "",
        f"Command: `{meta['command']}`",
        "",
        f"- Date: {meta['date']}, commit {meta['commit']}",
        f"- Machine: {meta['machine']}; load average {meta['load_average_1_5_15_min']} (a shared 2-core machine)",
        f"- One rollout: {RL2_N_ENVS} trials x {model.n_steps} steps = {rollout:,} env steps; train(): "
        f"{model.n_epochs} epochs of minibatches of {model.batch_size}, 1 torch thread",
        "",
        "| sequence pass | train() s per rollout (best) | rounds |",
        "|---|---:|---|",
    ]
    for name, values in times.items():
        lines.append(f"| {name} | {min(values):.2f} | {', '.join(f'{v:.2f}' for v in values)} |")
    speedup = min(times["step by step"]) / min(times["one call"])
    lines += [
        "",
        f"Step by step / one call: **{speedup:.1f}x** (best rounds).",
        "",
        f"Gradient norms on the first minibatch (clipped jointly at max_grad_norm = {model.max_grad_norm}):",
        "",
        "| rewards | mean abs value target | policy loss grad norm | vf_coef x value loss grad norm | "
        "value / policy | clip's scale of the policy gradient |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, n in norms.items():
        lines.append(
            f"| {name} | {n['returns']:.2f} | {n['policy']:.3f} | {n['value']:.3f} | {n['value'] / n['policy']:.0f} "
            f"| {n['scale']:.4f} |"
        )
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
