"""A ground-truth benchmark for IRL: rewards we know, optimal experts for them, and a score.

The paper could judge its result only indirectly. Here the expert optimises a known reward w*, so how
well a learner recovers the behaviour is a number: its true return under w* between a random policy's
(score 0) and the expert's (score 1). See `catalog` (the shipped rewards), `experts` (a cached DQN
trained on w*), `score` (true returns, the normalised score, confidence intervals), `traffic` (the
harder held-out traffic), `benchmark` (the protocol: every method x demonstrations x seed) and
`settings` (its own config sections and `--quick` budgets).
"""

from irldrive.groundtruth.catalog import resolve_reward, reward_names, shipped_rewards

__all__ = ["resolve_reward", "reward_names", "shipped_rewards"]
