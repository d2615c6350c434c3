"""The IRL loop: the in-memory core with fake RL steps (termination, the iteration limit, what the RL
step sees, continuing a history, every registered method), the registry, and the run folder with
irldrive's DQN on tiny settings (files, a kill and --resume, the same numbers in memory)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from irldrive.data.visits import visits_from_trajectories
from irldrive.errors import UserError
from irldrive.experiment import load_experiment
from irldrive.experts.generate import scripted_demonstrations
from irldrive.irl import core, loop
from irldrive.irl.demos import demonstrations_mu
from irldrive.irl.methods import REGISTRY, IRLProblem, get_method, method_names
from irldrive.irl.methods.projection import projection_update
from irldrive.rewards import LinearReward
from tests.small_configs import BENCHMARK_QUICK_SETTINGS, QUICK_DISCRIMINATOR_SETTINGS

D = 208
MU_E = np.zeros(D)
MU_E[:4] = [0.4, 0.3, 0.2, 0.1]
MU_0 = 0.5 * np.eye(D)[10]


class ScriptedRL:
    """A policy is its feature-expectation vector: pi(i) = f mu_E + (1 - f) e_(10+i) / 2 with
    f = min(1, i / 4), so the mus are not collinear and mu(4) = mu_E."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, np.ndarray]] = []

    def __call__(self, i: int, reward: LinearReward) -> np.ndarray:
        self.calls.append((i, np.asarray(reward.weights)))
        f = min(1.0, i / 4)
        return f * MU_E + (1 - f) * 0.5 * np.eye(D)[10 + i]


def exact_mu(policy: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray, float]:
    return policy, np.zeros(D), 0.0


def _learn(rl: Any, method: str = "projection", **kwargs: Any) -> core.IRLResult[np.ndarray]:
    defaults: dict[str, Any] = {
        "iterations": 3,
        "epsilon": 0.0,
        "initial_policy": MU_0,
        "log": lambda s: None,
    }
    return core.apprenticeship_learning(
        MU_E,
        method=get_method(method, IRLProblem(iterations=kwargs.get("iterations", 3))),
        rl_step=rl,
        estimate_mu=exact_mu,
        **{**defaults, **kwargs},
    )


def test_the_rl_step_gets_unit_rewards_of_the_projections_w() -> None:
    rl = ScriptedRL()
    result = _learn(rl)
    h = result.history
    assert h.done == 3 and [i for i, _ in rl.calls] == [1, 2, 3]
    np.testing.assert_array_equal(h.mus[0], MU_0)
    np.testing.assert_allclose(h.ws[0], MU_E - MU_0)  # w(1) = mu_E - mu(0)
    for (_, w), w_unscaled in zip(rl.calls, h.ws, strict=False):
        np.testing.assert_allclose(w, w_unscaled / np.linalg.norm(w_unscaled), rtol=1e-6)
    expected = projection_update(mu_expert=MU_E, mus=h.mus[:2], mu_bar=h.mus[0])
    np.testing.assert_allclose(h.ws[1], expected.w)
    assert all(a >= b - 1e-12 for a, b in zip(h.ts, h.ts[1:], strict=False))  # t never grows
    assert sorted(result.policies) == [0, 1, 2, 3]
    assert core.final_policy(get_method("projection"), h, "last") == {3: 1.0}


def test_stops_once_t_is_within_epsilon() -> None:
    rl = ScriptedRL()  # mu(4) = mu_E: t drops to 0 after iteration 4 of at most 10
    h = _learn(rl, iterations=10, epsilon=1e-9).history
    assert h.done == 4 and h.ts[-1] <= 1e-9 and len(rl.calls) == 4


@pytest.mark.parametrize(("name", "epsilon"), [("projection", 0.05), ("max_margin", 1e-6)])
def test_the_hull_methods_converge_with_a_best_responding_rl_step(name: str, epsilon: float) -> None:
    """The RL step returns the best of five fixed policies for its reward; mu_E lies inside their hull.
    The projection closes t = 0.44 to within 0.05, max-margin finds the hull exactly, and the final
    mixture's mu lies within epsilon of mu_E."""
    rng = np.random.default_rng(0)
    policies = [rng.dirichlet(np.ones(6)) for _ in range(5)]
    mu_e = 0.3 * policies[0] + 0.5 * policies[2] + 0.2 * policies[4]

    def best_response(i: int, reward: LinearReward) -> np.ndarray:
        return policies[int(np.argmax([np.asarray(reward.weights) @ mu for mu in policies]))]

    method = get_method(name)
    h = core.apprenticeship_learning(
        mu_e,
        method=method,
        rl_step=best_response,
        estimate_mu=lambda policy, i: (policy, np.zeros(6), 0.0),
        iterations=20,
        epsilon=epsilon,
        initial_policy=policies[1],
        log=lambda s: None,
    ).history
    assert h.ts[-1] <= epsilon < h.ts[0] and h.done < 20
    mixture = core.final_policy(method, h, "mixture")
    mixed = sum(p * h.mus[i] for i, p in mixture.items())
    assert np.linalg.norm(mu_e - mixed) <= epsilon + 1e-6


def test_a_history_continues_as_if_never_stopped() -> None:
    whole = _learn(ScriptedRL(), iterations=4).history
    first = _learn(ScriptedRL(), iterations=2)
    rest = _learn(ScriptedRL(), iterations=4, history=first.history, initial_policy=None)
    assert sorted(rest.policies) == [3, 4]  # only what this call ran
    np.testing.assert_array_equal(np.stack(rest.history.ws), np.stack(whole.ws))
    np.testing.assert_array_equal(rest.history.method_state, whole.method_state)
    with pytest.raises(ValueError, match="another mu_expert"):
        core.apprenticeship_learning(
            MU_E + 0.1, method=get_method("projection"), rl_step=ScriptedRL(), estimate_mu=exact_mu,
            iterations=4, epsilon=0.0, history=first.history,
        )  # fmt: skip
    with pytest.raises(ValueError, match="initial_policy"):
        _learn(ScriptedRL(), initial_policy=None)


def test_on_iteration_sees_each_iteration_and_the_history_round_trips(tmp_path: Path) -> None:
    seen: list[int] = []
    h = _learn(ScriptedRL(), on_iteration=lambda h: seen.append(h.done)).history
    assert seen == [0, 1, 2, 3]
    h.save(tmp_path / "h.npz")
    back = core.IRLHistory.load(str(tmp_path / "h.npz"))
    np.testing.assert_array_equal(np.stack(back.ws), np.stack(h.ws))
    np.testing.assert_array_equal(back.method_state, h.method_state)
    assert back.ts == h.ts and back.done == 3
    (tmp_path / "bad.npz").write_text("no")
    with pytest.raises(UserError, match=r"bad\.npz: not a readable IRL state"):
        core.IRLHistory.load(tmp_path / "bad.npz")


@pytest.mark.parametrize("name", [n for n in method_names() if not get_method(n).uses_states])
def test_every_registered_linear_method_runs_in_the_core(name: str) -> None:
    """(The adversarial method learns from states: tests/test_adversarial.py runs it in the core.)"""
    method = get_method(name, IRLProblem(iterations=3))
    assert method.name == name and method.label
    result = _learn(ScriptedRL(), method=name)
    h = result.history
    assert h.done == 3 and all(np.isfinite(w).all() and np.linalg.norm(w) > 0 for w in h.ws)
    choice = core.final_policy(method, h, "last")
    assert set(choice) <= {1, 2, 3} and sum(choice.values()) == pytest.approx(1.0)
    assert method.has_single_reward("last") == (len(choice) == 1)


def test_the_registry_knows_the_four_methods_and_names_them_on_a_typo() -> None:
    assert method_names() == ("projection", "max_margin", "mwal", "adversarial") == tuple(REGISTRY)
    with pytest.raises(UserError) as err:
        get_method("foo")
    assert str(err.value) == "unknown IRL method 'foo' (known: adversarial, max_margin, mwal, projection)"


def test_a_method_reads_its_own_settings_from_the_table_of_its_name() -> None:
    config = load_experiment(None, ["irl.method=adversarial", "irl.adversarial.steps=7"])
    assert loop.irl_method(config).settings.steps == 7  # type: ignore[attr-defined]
    assert get_method("adversarial").settings.steps == 1500  # type: ignore[attr-defined]  # the default
    projection = load_experiment(None, ["irl.adversarial.steps=7"])  # a table the method does not read
    assert projection.irl.method_settings() is None and not hasattr(loop.irl_method(projection), "settings")
    for bad, message in (
        ("steps=0", "steps must be an integer >= 1"),
        ("learning_rate=inf", "learning_rate must be a positive number"),
        ("stepz=3", "unknown key 'stepz'"),
    ):
        with pytest.raises(UserError, match=rf"irl\.adversarial: {message}"):
            load_experiment(None, [f"irl.adversarial.{bad}"])


def test_the_final_policy_needs_a_trained_policy() -> None:
    h = _learn(ScriptedRL(), iterations=0).history
    assert h.done == 0
    with pytest.raises(UserError, match="no trained policy"):
        core.final_policy(get_method("projection"), h)


def test_the_readme_example_of_the_core_recovers_the_experts_mixture() -> None:
    policies = np.random.default_rng(0).dirichlet(np.ones(8), size=5)  # a policy is its mu here
    method = get_method("max_margin")
    result = core.apprenticeship_learning(
        policies[:3].mean(axis=0),  # mu_E: an expert mixing the first three
        method=method,
        rl_step=lambda i, r: policies[np.argmax(policies @ r.weights)],  # the best response to r = w·phi
        estimate_mu=lambda policy, i: (policy, np.zeros(8), 0.0),
        initial_policy=policies[4],
        iterations=10,
        epsilon=1e-6,
        log=lambda s: None,
    )
    assert result.history.done == 3 and result.history.ts[-1] <= 1e-6
    choice = core.final_policy(method, result.history, "mixture")
    assert choice == pytest.approx({1: 1 / 3, 2: 1 / 3, 3: 1 / 3}, abs=1e-4)


def test_the_core_and_the_methods_load_without_jax() -> None:
    code = "import sys, irldrive.irl; assert 'jax' not in sys.modules, 'jax imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


# The run folder and the in-memory helper with irldrive's DQN, on tiny settings.

# benchmark-irl --quick's DQN, roads and discriminator, without dqn.total_steps (the loop sets it from rl_iterations)
TINY = [*BENCHMARK_QUICK_SETTINGS, *QUICK_DISCRIMINATOR_SETTINGS]
TINY += ["dqn.validation_episodes=4", "irl.iterations=2", "irl.rl_iterations=50"]
TINY += ["irl.mu_episodes=4", "final.retrain=false"]


@pytest.fixture(scope="module")
def tiny() -> tuple[Any, np.ndarray]:
    """The README's example: scripted demonstrations -> mu_E, on tiny settings."""
    config = load_experiment(None, TINY)
    demos = scripted_demonstrations(config.demos.expert, config.sim, episodes=4, seed=0)
    return config, demonstrations_mu(demos, config)


def test_a_killed_run_resumes_to_the_same_numbers_as_in_memory(
    tiny: tuple[Any, np.ndarray], tmp_path: Path
) -> None:
    config, mu_e = tiny
    assert loop.rl_step_dqn(config).total_steps == 50 * config.dqn.n_envs
    memory = loop.irl_in_memory(config, mu_e, log=lambda s: None)
    assert memory.history.done == 2 and sorted(memory.policies) == [0, 1, 2]

    def kill_before_step_2(message: str) -> None:
        if message.startswith("iteration 2: training"):
            raise KeyboardInterrupt

    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        loop.run_irl(config, mu_e, str(out), progress=False, log=kill_before_step_2)
    assert loop.IRLHistory.load(out / loop.STATE_FILE).done == 1
    with pytest.raises(UserError, match="--resume"):
        loop.run_irl(config, mu_e, out, progress=False, log=lambda s: None)
    with pytest.raises(UserError, match="other demonstrations"):
        loop.run_irl(config, mu_e + 0.01, out, resume=True, progress=False, log=lambda s: None)
    # RL step 2 warm-starts from step 1's checkpoint: the numbers of an uninterrupted run
    h = loop.run_irl(config, mu_e, out, resume=True, progress=False, log=lambda s: None)
    np.testing.assert_array_equal(np.stack(h.ws), np.stack(memory.history.ws))
    np.testing.assert_array_equal(np.stack(h.mus), np.stack(memory.history.mus))

    for i in (1, 2):
        w = np.load(loop.iteration_dir(out, i) / "weights.npy")
        np.testing.assert_allclose(np.linalg.norm(w), 1.0, rtol=1e-6)
        assert (loop.iteration_dir(out, i) / "rl" / "q_network.npz").exists()
    records = [json.loads(x) for x in (out / loop.METRICS_FILE).read_text().splitlines()]
    assert [r["iteration"] for r in records] == [0, 1, 2]
    assert loop.final_choice(config, h) == {2: 1.0}
    assert (out / "q_network.npz").read_bytes() == (
        loop.iteration_dir(out, 2) / "rl" / "q_network.npz"
    ).read_bytes()


def test_the_adversarial_method_resumes_to_the_same_reward_network_as_in_memory(tmp_path: Path) -> None:
    """The method that learns from states: its history keeps each policy's states, so a loop killed
    after iteration 1 learns the same reward networks as one never stopped."""
    config = load_experiment(None, [*TINY, "irl.method=adversarial"])
    demos = scripted_demonstrations(config.demos.expert, config.sim, episodes=4, seed=0)
    mu_e = demonstrations_mu(demos, config)
    visits = visits_from_trajectories(demos, gamma=config.dqn.gamma)
    memory = loop.irl_in_memory(config, mu_e, expert_visits=visits, log=lambda s: None)
    assert memory.history.done == 2 and len(memory.history.visits) == 3

    def kill_before_step_2(message: str) -> None:
        if message.startswith("iteration 2: training"):
            raise KeyboardInterrupt

    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        loop.run_irl(config, mu_e, out, expert_visits=visits, progress=False, log=kill_before_step_2)
    h = loop.run_irl(config, mu_e, out, expert_visits=visits, resume=True, progress=False, log=lambda s: None)
    np.testing.assert_array_equal(np.stack(h.ws), np.stack(memory.history.ws))
    for i in (1, 2):
        assert (loop.iteration_dir(out, i) / "reward_net.npz").exists()
        assert not (loop.iteration_dir(out, i) / "weights.npy").exists()
    records = [json.loads(x) for x in (out / loop.METRICS_FILE).read_text().splitlines()]
    assert "w_next" not in records[-1]  # the network's parameters stay in irl_state.npz
    with pytest.raises(ValueError, match="expert_visits"):
        loop.irl_in_memory(config, mu_e, log=lambda s: None)
