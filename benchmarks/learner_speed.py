"""irldrive's DQN against Stable-Baselines3's DQN, side by side in one process, plus the compute floor.

    python benchmarks/learner_speed.py [--updates-per-step 0.25] [--batch 32] [--json]

1. irldrive: `irldrive.rl.train` (n_envs roads in one jitted scan) for --steps env steps, timed after a
   warm-up call that compiles it.
2. Stable-Baselines3: `DQN("MlpPolicy", net_arch=[160, 160])` on irldrive's Gymnasium env
   (`irldrive/Highway-v0`, one road), same batch size and the same updates per env step, for
   --sb3-steps env steps (after its learning_starts warm-up, which is not timed), with one PyTorch
   thread by default (measured faster than torch's default here; see --torch-threads).
3. The floor: one compiled update at batch 32, timed in a scan of updates, against
   FLOPs per update / the measured matmul rate of this machine (1024^3 float32 matmuls under XLA),
   both in CPU seconds of this process, i.e. per core, best of 7 interleaved rounds. XLA runs on one
   core by default, as under the `irldrive` command (`irldrive.cpu_threads`: split over two cores,
   the small kernels of an update spend more CPU in the split than they save; --xla-threads all).

FLOPs per update (2 per multiply-add, dense layers only): the online forward pass on s and the target
forward pass on s' (2 x forward), the weight gradients of every layer (1 x forward) and the input
gradients of every layer but the first (whose input is data): B * (3 F + 2 sum_{l>=2} n_in n_out),
F = 2 sum_l n_in n_out. Adam, the sampling and the loss are left out, so the floor is optimistic.

Step 2 needs the `bench` extra (stable-baselines3 and a CPU PyTorch) and is skipped without it. Machines are shared and noisy: read
the ratio, not the absolute figures.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import json
import math
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.cpu_threads import limit_xla_threads
from irldrive.rewards import handmade_weights
from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import optimizer, update
from irldrive.rl.network import init_q_network, network_flops
from irldrive.rl.replay import batch_at, replay_add, replay_init, uniform_rows
from irldrive.rl.session import train
from irldrive.sim.params import SimParams

HIDDEN = (160, 160)


def update_flops(batch: int, params: SimParams, *, double_dqn: bool = False) -> int:
    """Dense FLOPs of one DQN update (see the module docstring)."""
    sizes = (params.n_features, *HIDDEN, 3)
    forward = network_flops(n_features=params.n_features, n_actions=3, hidden=HIDDEN)
    input_grads = sum(2 * i * o for i, o in itertools.pairwise(sizes[1:]))
    passes = 3 + (1 if double_dqn else 0)
    return batch * (passes * forward + input_grads)


def _matmul_runner(n: int = 1024, repeats: int = 20) -> tuple[Callable[[], None], float]:
    """A compiled chain of `repeats` n x n float32 matmuls, and its FLOPs."""
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.float32)
    f = jax.jit(lambda x: jax.lax.fori_loop(0, repeats, lambda _, y: (y @ a) * (1.0 / n), x))
    f(a).block_until_ready()
    return lambda: f(a).block_until_ready(), 2.0 * n**3 * repeats


def _update_runner(batch: int, params: SimParams, n: int = 2000) -> Callable[[], None]:
    """A compiled scan of `n` DQN updates at `batch`, each sampling from a full replay."""
    config = DQNConfig(
        hidden=HIDDEN, batch_size=batch, buffer_size=10_000, n_step=1, prioritized_replay=False
    )
    k = jax.random.key(0)
    online = init_q_network(k, n_features=params.n_features, n_actions=3, hidden=HIDDEN, n_bins=params.n_bins)
    target = jax.tree.map(jnp.copy, online)
    replay = replay_add(
        replay_init(10_000, params.n_sensors),
        bins=jax.random.randint(k, (10_000, params.n_sensors), 0, params.n_bins),
        actions=jax.random.randint(k, (10_000,), 0, 3),
        next_bins=jax.random.randint(jax.random.key(1), (10_000, params.n_sensors), 0, params.n_bins),
        terminated=jax.random.uniform(k, (10_000,)) < 0.01,
    )
    w = jnp.asarray(handmade_weights(params))

    @jax.jit
    def run(online, opt_state):
        def body(carry, key):
            online, opt_state = carry
            batch_ = batch_at(replay, uniform_rows(replay, key, batch))
            online, opt_state, info = update(online, target, opt_state, batch_, w, jnp.ones(batch), config)
            return (online, opt_state), info.loss

        return jax.lax.scan(body, (online, opt_state), jax.random.split(jax.random.key(2), n))

    opt_state = optimizer(config).init(online)
    jax.block_until_ready(run(online, opt_state))
    return lambda: jax.block_until_ready(run(online, opt_state))


def update_against_floor(params: SimParams, *, batch: int = 32, rounds: int = 7) -> tuple[float, float]:
    """(CPU seconds per compiled update at `batch`, matmul FLOP/s per CPU second, i.e. per core): the
    best of `rounds` interleaved timings of each."""
    n_updates = 2000
    update, (matmul, mm_flops) = _update_runner(batch, params, n_updates), _matmul_runner()
    best_update = best_matmul = math.inf
    for _ in range(rounds):
        best_update = min(best_update, _seconds(update))
        best_matmul = min(best_matmul, _seconds(matmul))
    return best_update / n_updates, mm_flops / best_matmul


def _seconds(fn: Callable[[], None]) -> float:
    """CPU seconds of this process (all its threads): per-core figures, which other processes on the
    shared cores do not inflate (wall time does)."""
    t = time.process_time()
    fn()
    return time.process_time() - t


def irldrive_speed(
    steps: int, *, batch: int, updates_per_step: float, n_envs: int, params: SimParams
) -> dict:
    gradient_steps = updates_per_step * n_envs
    if gradient_steps < 1 or abs(gradient_steps - round(gradient_steps)) > 1e-9:
        raise SystemExit(f"--updates-per-step x n_envs must be a whole number >= 1, got {gradient_steps}")
    config = DQNConfig(
        hidden=HIDDEN,
        n_envs=n_envs,
        batch_size=batch,
        train_frequency=1,
        gradient_steps=round(gradient_steps),
        learning_starts=1_000,
        n_step=1,  # SB3's DQN has 1-step targets, hard target copies, a uniform replay and
        target_update_interval=250,  # a Huber loss of delta 1: compare the same algorithm
        tau=1.0,
        prioritized_replay=False,
        huber_delta=1.0,
        validation_episodes=0,  # SB3 keeps its last network too (and averages none)
        snapshot_average=0.0,
        dense_training_traffic=False,  # SB3 trains on the Gymnasium env's own traffic
        total_steps=steps,
        chunk_steps=min(steps, 20_000),
    )
    w = handmade_weights(params)
    warm = train(config, w, params)  # compiles
    timed = train(config, w, params, init=warm.state)  # a warm replay: updates from the first step
    env_steps = int(timed.state.step) * n_envs
    updates = int(timed.state.n_updates)
    return {
        "env_steps": env_steps,
        "updates": updates,
        "seconds": timed.seconds,
        "env_steps_per_s": env_steps / timed.seconds,
        "updates_per_s": updates / timed.seconds,
        "n_envs": n_envs,
    }


def sb3_speed(steps: int, *, batch: int, updates_per_step: float, params: SimParams, threads: int) -> dict:
    import gymnasium as gym
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(threads)
    import irldrive.envs  # noqa: F401  (registers irldrive/Highway-v0)

    if updates_per_step >= 1:
        train_freq, gradient_steps = 1, round(updates_per_step)
    else:
        train_freq, gradient_steps = round(1 / updates_per_step), 1
    env = gym.make("irldrive/Highway-v0")
    learning_starts = 1_000
    model = DQN(
        "MlpPolicy",
        env,
        policy_kwargs={"net_arch": list(HIDDEN)},
        batch_size=batch,
        train_freq=train_freq,
        gradient_steps=gradient_steps,
        learning_starts=learning_starts,
        buffer_size=100_000,
        device="cpu",
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=learning_starts)  # fills the replay, untimed
    updates0 = model._n_updates
    t = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    seconds = time.perf_counter() - t
    updates = model._n_updates - updates0
    env.close()
    return {
        "env_steps": steps,
        "updates": updates,
        "seconds": seconds,
        "env_steps_per_s": steps / seconds,
        "updates_per_s": updates / seconds,
        "torch_threads": torch.get_num_threads(),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200_000, help="irldrive env steps to time")
    ap.add_argument("--sb3-steps", type=int, default=10_000, help="Stable-Baselines3 env steps to time")
    ap.add_argument("--batch", type=int, default=32, help="minibatch size of both learners")
    ap.add_argument("--updates-per-step", type=float, default=0.25, help="gradient updates per env step")
    ap.add_argument("--n-envs", type=int, default=32, help="irldrive's roads side by side")
    ap.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="PyTorch threads for SB3 (default 1: its best here; torch's default of one per core "
        "collapses to ~25 steps/s when the two cores are shared)",
    )
    ap.add_argument(
        "--xla-threads",
        default="1",
        help="cores XLA splits a kernel over, as the irldrive command (default 1; 'all': every core)",
    )
    ap.add_argument("--rounds", type=int, default=7, help="interleaved timings of the update and the floor")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    xla_threads = limit_xla_threads(None if args.xla_threads == "all" else int(args.xla_threads))
    params = SimParams()

    ours = irldrive_speed(
        args.steps,
        batch=args.batch,
        updates_per_step=args.updates_per_step,
        n_envs=args.n_envs,
        params=params,
    )
    theirs = None  # without the `bench` extra, irldrive's figures alone
    if importlib.util.find_spec("stable_baselines3") is not None:
        theirs = sb3_speed(
            args.sb3_steps,
            batch=args.batch,
            updates_per_step=args.updates_per_step,
            params=params,
            threads=args.torch_threads,
        )
    per_update, rate = update_against_floor(params, rounds=args.rounds)
    flops = update_flops(32, params)
    floor = flops / rate
    result = {
        "xla_threads": xla_threads,
        "updates_per_env_step": args.updates_per_step,
        "batch_size": args.batch,
        "irldrive": ours,
        "sb3": theirs,
        "ratio_vs_sb3": None if theirs is None else ours["env_steps_per_s"] / theirs["env_steps_per_s"],
        "update_batch32_cpu_us": per_update * 1e6,
        "update_flops": flops,
        "matmul_gflops_per_core": rate / 1e9,
        "floor_us": floor * 1e6,
        "update_fraction_of_floor": floor / per_update,
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(
        f"updates per env step {args.updates_per_step}, batch {args.batch}, network 208-160-160-3, "
        f"XLA on {xla_threads} core(s)"
    )
    for name, r in (("irldrive", ours), ("stable-baselines3", theirs)):
        if r is None:
            print(f"  {name:18s} not installed (pip install 'irldrive[bench]')")
            continue
        print(
            f"  {name:18s} {r['env_steps_per_s']:10,.0f} env steps/s {r['updates_per_s']:9,.0f} updates/s "
            f"({r['env_steps']:,} steps in {r['seconds']:.1f} s)"
        )
    if theirs is not None:
        print(f"  ratio irldrive / SB3: {result['ratio_vs_sb3']:.1f}x")
    print(
        f"compiled update at batch 32: {per_update * 1e6:.0f} CPU-us ({1 / per_update:,.0f}/s per core); "
        f"floor {flops / 1e6:.1f} MFLOP / {rate / 1e9:.1f} GFLOP/s per core = {floor * 1e6:.0f} us "
        f"({1 / floor:,.0f}/s): {100 * floor / per_update:.0f}% of the floor"
    )


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
