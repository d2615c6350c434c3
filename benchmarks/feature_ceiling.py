"""How well can the paper's network drive from the 208 features alone? DAgger with the scripted expert.

    python benchmarks/feature_ceiling.py [--rounds 4] [--episodes 1000] [--run runs/dqn ...] [--json]

The hand-made DQN misses issue 4's 99% collision-free bar. Is that the features (a memoryless policy
on 13 binned sensors cannot see enough to drive safely) or the learner? This settles it from below:
DAgger (`irldrive.baselines.dagger`) fits the DQN's own network (208 one-hot inputs, 160-160 ReLU,
3 outputs) to the scripted expert's actions in the states the network itself reaches, the expert
reading the whole state as the oracle. Each round's network drives the same seeded evaluation roads
as `benchmarks/dqn_seeds.py` (1,000 episodes of seed 12345, `irldrive train`'s test roads), so the
figures compare. Then every policy's return under the hand-made reward on those roads: the scripted
expert (collision-free), the last DAgger network and each `--run` (a trained `irldrive train` run
folder), undiscounted and discounted at gamma = 0.99 (what the DQN maximises): if a DQN that crashes
out-scores the collision-free expert, its crashes are not a failure to optimise that reward's
discounted return as far as the expert does, and a safer policy must come from the learner's
optimisation of the rare states, or from another reward.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from irldrive.cpu_threads import limit_xla_threads
from irldrive.errors import UserError


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=4, help="DAgger rounds (round 0 is behaviour cloning)")
    ap.add_argument("--episodes", type=int, default=1000, help="labelled episodes added per round")
    ap.add_argument("--updates", type=int, default=20_000, help="Adam steps of each round's fit")
    ap.add_argument("--seed", type=int, default=1, help="roads of round r: seed + r")
    ap.add_argument("--home-lane", type=int, default=0, help="the scripted expert's home lane")
    ap.add_argument("--run", type=Path, action="append", default=[], help="a trained run folder to compare")
    ap.add_argument("--eval-episodes", type=int, default=1000)
    ap.add_argument("--eval-seed", type=int, default=12345)
    ap.add_argument("--gamma", type=float, default=0.99, help="discount of the discounted return")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    limit_xla_threads(1)  # as the irldrive command
    try:
        _measure(args)
    except UserError as e:
        raise SystemExit(f"error: {e}") from None


def _measure(args: argparse.Namespace) -> None:
    import jax.numpy as jnp
    import numpy as np

    from irldrive.baselines.dagger import DaggerRound, dagger
    from irldrive.eval.evaluation import evaluate
    from irldrive.eval.rollouts import greedy_policy, load_run_network
    from irldrive.experts.scripted import ScriptedStyle, scripted_policy
    from irldrive.rewards import handmade_weights, linear_reward
    from irldrive.sim.params import SimParams
    from irldrive.sim.rollout import Policy, rollout_episodes
    from irldrive.sim.scenarios import seeded_road_batches

    params = SimParams()
    style = ScriptedStyle(home_lane=args.home_lane)
    weights = jnp.asarray(handmade_weights(params))
    t0 = time.perf_counter()
    rounds_out = []

    def report(r: DaggerRound) -> None:
        ev = evaluate(r.network, params, episodes=args.eval_episodes, seed=args.eval_seed)
        rounds_out.append(
            {
                "round": r.round,
                "rows": r.rows,
                "collision_free": 1.0 - ev.collision_rate,
                "car_ahead": ev.kinds.car_ahead,
                "car_beside": ev.kinds.car_beside,
                "wall": ev.kinds.wall,
                "seconds": time.perf_counter() - t0,
            }
        )
        if not args.json:
            o = rounds_out[-1]
            print(
                f"round {r.round}: {o['rows']:,} pairs, {100 * o['collision_free']:.1f}% of "
                f"{args.eval_episodes} episodes collision-free ({o['car_ahead']} ahead, {o['car_beside']} "
                f"beside, {o['wall']} wall), {o['seconds']:.0f} s so far",
                flush=True,
            )

    rounds = dagger(
        style, params, rounds=args.rounds, episodes=args.episodes, seed=args.seed, updates=args.updates,
        on_round=report,
    )  # fmt: skip

    def returns(policy: Policy) -> dict[str, float]:
        # the evaluation roads of irldrive.eval.evaluation.evaluate (its default batch of 256)
        sums, discounted, crashes, steps, total = [], [], 0, 0, 0.0
        for k_run, initial in seeded_road_batches(args.eval_seed, args.eval_episodes, params, batch=256):
            out = rollout_episodes(policy, k_run, initial, params)
            r = jnp.where(out.valid[:, 1:], linear_reward(weights, out.bins[:, 1:], params.n_bins), 0.0)
            sums.append(np.asarray(jnp.sum(r, axis=1)))
            discounted.append(np.asarray(jnp.sum(r * args.gamma ** jnp.arange(r.shape[1]), axis=1)))
            crashes += int(np.sum(np.asarray(out.collision)))
            steps += int(jnp.sum(out.valid[:, 1:]))
            total += float(jnp.sum(r))
        return {
            "collision_free": 1.0 - crashes / args.eval_episodes,
            "return": float(np.concatenate(sums).mean()),
            "discounted_return": float(np.concatenate(discounted).mean()),
            "reward_per_step": total / steps,
        }

    policies: dict[str, dict[str, float]] = {
        f"scripted expert (home lane {args.home_lane})": returns(scripted_policy(style, params)),
        f"DAgger round {rounds[-1].round}": returns(greedy_policy(rounds[-1].network)),
    }
    for run in args.run:
        q, run_params = load_run_network(run)
        if run_params != params:
            raise UserError(f"{run}: trained with other simulator parameters than the defaults")
        policies[str(run)] = returns(greedy_policy(q))
    if args.json:
        print(json.dumps({"rounds": rounds_out, "returns": policies}, indent=2))
        return
    print(f"\nreturns under the hand-made reward on the {args.eval_episodes} evaluation roads:")
    width = max(len(k) for k in policies)
    print(f"{'policy':<{width}}  collision-free  return  discounted (gamma {args.gamma:g})  reward/step")
    for name, p in policies.items():
        print(
            f"{name:<{width}}  {100 * p['collision_free']:13.1f}%  {p['return']:6.1f}  "
            f"{p['discounted_return']:24.2f}  {p['reward_per_step']:11.3f}"
        )


if __name__ == "__main__":
    main()
