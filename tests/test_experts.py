"""The scripted expert: collision-free and in its lane over a batch of random and hard roads, passes and
returns home, steers without weaving; its style's validation; the `irldrive demos` command."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from irldrive.cli import build_parser, main
from irldrive.commands.demos import resolve
from irldrive.data.summary import summarise
from irldrive.data.trajectories import Trajectories
from irldrive.experts.generate import scripted_demonstrations
from irldrive.experts.scripted import (
    ScriptedStyle,
    check_style,
    choose_lane,
    heading_step,
    max_heading_steps,
    scripted_policy,
    steer_towards,
)
from irldrive.sim.dynamics import bicycle_step, steering_angle
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import rollout_episodes
from irldrive.sim.scenarios import fixed_scenario, random_scenarios, stack_states
from irldrive.sim.state import SimState

P = SimParams()
STYLE = ScriptedStyle()
BATCH = 64  # the chunk of `irldrive demos`, so the command below reuses this compilation


def road(ego_lane: int, cars: list[tuple[int, float, float]]) -> SimState:
    """An initial state: the agent at x = 0 in ego_lane, cars as (lane, metres ahead, speed)."""
    n = P.max_cars
    used = [c[0] for c in cars]
    free = [lane for lane in range(P.n_lanes) if lane not in used]
    rows = [*cars, *[(free[0], -1e3, P.car_speed_min)] * (n - len(cars))]
    return SimState(
        ego_x=jnp.float32(0.0),
        ego_y=jnp.float32(P.lane_centre(ego_lane)),
        ego_heading=jnp.float32(0.0),
        car_x=jnp.asarray([r[1] for r in rows], jnp.float32),
        car_lane=jnp.asarray([r[0] for r in rows], jnp.int32),
        car_speed=jnp.asarray([r[2] for r in rows], jnp.float32),
        car_active=jnp.asarray([i < len(cars) for i in range(n)]),
        t=jnp.int32(0),
    )


HARD = {
    "car_ahead": fixed_scenario("car_ahead", P),
    "two_cars": fixed_scenario("two_cars", P),
    "car_next_lane": fixed_scenario("car_next_lane", P),
    # A car ahead in its lane, another closer ahead in the next lane: the way out closes unless it
    # crosses to the far lane early (this crashed a version without the way-out check).
    "boxed_in": road(0, [(1, 14.6, 10.4), (0, 32.7, 8.0)]),
    # The closest and fastest-closing cars a reset can make, in two lanes at once.
    "wall_of_cars": road(0, [(0, 20.0, 8.0), (1, 21.0, 8.0)]),
    "wall_of_cars_left": road(2, [(2, 20.0, 8.0), (1, 21.0, 8.0)]),
    "middle_lane": road(1, [(1, 20.0, 8.0), (0, 24.0, 8.0)]),
    "far_from_home": road(2, [(0, 30.0, 12.0)]),
}


@pytest.fixture(scope="module")
def expert_batch() -> Trajectories:
    hard = stack_states(list(HARD.values()))
    rand = random_scenarios(jax.random.key(2024), BATCH - len(HARD), P)
    initial = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), hard, rand)
    batch = rollout_episodes(scripted_policy(STYLE, P), jax.random.key(7), initial, P)
    return Trajectories.from_episode_batch(batch, P, {"expert": "scripted"}, 2024)


def test_expert_never_collides_on_random_and_hard_roads(expert_batch: Trajectories) -> None:
    s = summarise(expert_batch)
    hard_names = list(HARD)
    crashed = [hard_names[e] if e < len(HARD) else f"random {e}" for e in s.collision_episodes]
    assert s.collisions == 0, crashed
    assert np.all(expert_batch.episode_lengths == P.max_steps)


def test_expert_keeps_to_lane_centres_outside_lane_changes(expert_batch: Trajectories) -> None:
    s = summarise(expert_batch)
    assert s.keeping_abs_offset < 0.3
    assert s.keeping_fraction > 0.6  # most of the time it is not changing lanes
    # Between changes it sits at a centre rather than drifting or weaving across the lane.
    from irldrive.eval.metrics import near_lane_change

    keeping = ~near_lane_change(expert_batch.lane, expert_batch.episode_index, 10)
    assert np.mean(np.abs(expert_batch.lateral_offset[keeping]) > 0.5) < 0.01


def test_expert_prefers_its_home_lane(expert_batch: Trajectories) -> None:
    s = summarise(expert_batch)
    assert s.lane_fractions[STYLE.home_lane] > 0.5
    assert s.lane_fractions[0] > s.lane_fractions[1] > 0.05  # it passes in lane 1 ...
    assert s.lane_changes > 0


def test_expert_passes_a_car_ahead_and_returns_home(expert_batch: Trajectories) -> None:
    lanes = expert_batch.lane[expert_batch.episode(list(HARD).index("car_ahead"))]
    first_pass = int(np.argmax(lanes == 1))
    assert first_pass > 0, "it never left lane 0"
    assert np.any(lanes[first_pass:] == 0), "it never returned home"
    ego = expert_batch.ego[expert_batch.episode(list(HARD).index("car_ahead"))]
    cars = expert_batch.cars[expert_batch.episode(list(HARD).index("car_ahead"))]
    back = first_pass + int(np.argmax(lanes[first_pass:] == 0))
    # It returns only once it is past the car (which stays in lane 0 at x = 30 + 9 t).
    car_x = 30.0 + 9.0 * back * P.dt
    assert ego[back, 0] > car_x, (ego[back, 0], car_x, cars[back])
    far = expert_batch.lane[expert_batch.episode(list(HARD).index("far_from_home"))]
    # The car in lane 0 is too near to return in front of it, so it moves one lane nearer home at once
    # and returns home only after passing it.
    assert far[0] == 2 and 0 < int(np.argmax(far == 1)) < 30 and np.any(far == 0)


def test_steering_reaches_the_next_lane_centre_without_weaving() -> None:
    k_max = max_heading_steps(STYLE, P)

    @jax.jit
    def drive(target: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        def body(carry, _):  # type: ignore[no-untyped-def]
            x, y, h = carry
            a = steer_towards(y, h, target, style=STYLE, params=P)
            x, y, h = bicycle_step(x, y, h, steering_angle(a, P), P)
            return (x, y, h), (y, h, a)

        init = (jnp.float32(0.0), jnp.float32(P.lane_centre(0)), jnp.float32(0.0))
        _, (ys, hs, acts) = jax.lax.scan(body, init, None, length=60)
        return ys, hs, acts

    target = P.lane_centre(1)
    ys, hs, acts = (np.asarray(v) for v in drive(jnp.float32(target)))
    assert abs(ys[-1] - target) < 0.15 and abs(hs[-1]) < 1e-4
    assert ys.max() < target + 0.15  # no overshoot past half the smallest correction
    assert np.all(np.diff(ys) > -0.1)  # it never swings back towards where it came from
    assert np.abs(hs).max() <= k_max * heading_step(P) + 1e-4
    # ys[t], hs[t] follow acts[t]. Once at the centre with the wheel straight, it holds it straight.
    settled = int(np.argmax((np.abs(ys - target) < 0.15) & (np.abs(hs) < 1e-4)))
    assert 0 < settled < 20 and np.all(acts[settled + 1 :] == 0)
    # Holding the centre: no steering at all.
    ys0, _, acts0 = (np.asarray(v) for v in drive(jnp.float32(P.lane_centre(0))))
    assert np.all(acts0 == 0) and np.allclose(ys0, P.lane_centre(0))


def test_another_home_lane_is_chosen_on_an_empty_road() -> None:
    left = ScriptedStyle(home_lane=2)
    state = fixed_scenario("empty_road", P)
    assert int(jax.jit(lambda s: choose_lane(s, style=left, params=P))(state)) == 2
    assert int(jax.jit(lambda s: choose_lane(s, style=STYLE, params=P))(state)) == 0


def test_policy_is_cached_and_deterministic() -> None:
    assert scripted_policy(STYLE, P) is scripted_policy(ScriptedStyle(), SimParams())
    assert scripted_policy(STYLE, P) is not scripted_policy(ScriptedStyle(home_lane=1), P)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"home_lane": -1}, "home_lane"),
        ({"pass_distance": 0.0}, "pass_distance"),
        ({"return_gap": float("nan")}, "return_gap"),
        ({"min_stay": -1.0}, "min_stay"),
        ({"max_heading_deg": 95.0}, "max_heading_deg"),
        ({"safety_horizon": 0}, "safety_horizon"),
        ({"critical_steps": 80}, "critical_steps"),
        ({"escape_delay": 2.5}, "escape_delay"),
        ({"steer_deadband": True}, "steer_deadband"),
    ],
)
def test_style_validation(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ScriptedStyle(**kwargs)  # type: ignore[arg-type]


def test_style_must_fit_the_road() -> None:
    with pytest.raises(ValueError, match="below n_lanes"):
        check_style(ScriptedStyle(home_lane=3), P)
    with pytest.raises(ValueError, match="at least one steering step"):
        check_style(ScriptedStyle(max_heading_deg=5.0), P)
    with pytest.raises(ValueError, match="safety_margin"):
        check_style(ScriptedStyle(safety_margin=2.5), P)
    assert STYLE.to_dict()["home_lane"] == 0 and dataclasses.asdict(STYLE) == STYLE.to_dict()


# ---------------------------------------------------------------- the command


def test_demos_generate_show_and_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demos" / "paper.npz"
    assert main(["demos", "--expert", "scripted", "--episodes", "4", "--seed", "0", "--out", str(out)]) == 0
    tr = Trajectories.load(out, P)
    assert tr.n_episodes == 4 and tr.seed == 0 and tr.source["style"] == STYLE.to_dict()  # type: ignore[index]
    printed = capsys.readouterr().out
    assert "collisions" in printed and "time in lane 0" in printed

    # Episode i depends on (seed, chunk, i) only: a smaller set is the start of a larger one.
    small = scripted_demonstrations(STYLE, P, episodes=2, seed=0, chunk=BATCH)
    assert small.source == {"expert": "scripted", "style": STYLE.to_dict()} and small.seed == 0
    assert np.array_equal(tr.ego[: small.n_states], small.ego)

    assert main(["demos", "show", str(out)]) == 0
    printed = capsys.readouterr().out
    for word in ("episodes", "steps", "collisions", "lane changes", "mean |lateral offset|"):
        assert word in printed
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    assert main(["demos", "check", "--episodes", "10"]) == 0
    assert "PASS: 0 collisions in 10 episodes" in capsys.readouterr().out


def test_demos_refuses_bad_styles_and_recorded_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], expert_batch: Trajectories
) -> None:
    assert main(["demos", "--style.home_lane", "5", "--out", str(tmp_path / "x.npz")]) == 2
    assert "home_lane must be below n_lanes" in capsys.readouterr().err
    assert main(["demos", "--style.pass_distance", "-1", "--out", str(tmp_path / "x.npz")]) == 2
    assert "--style: ScriptedStyle.pass_distance must be a positive" in capsys.readouterr().err
    recorded = tmp_path / "mine.npz"
    one = {name: getattr(expert_batch, name)[expert_batch.episode(0)] for name in Trajectories._ARRAYS[:-1]}
    lengths = expert_batch.episode_lengths[:1]
    Trajectories(**one, episode_lengths=lengths, params=P, source="person", seed=None).save(recorded)
    assert main(["demos", "--episodes", "1", "--out", str(recorded)]) == 2
    assert "recorded (person) episodes" in capsys.readouterr().err
    assert main(["demos", "show", str(tmp_path / "missing.npz")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_demos_options_come_from_the_config_then_the_flags(tmp_path: Path) -> None:
    config = tmp_path / "exp.toml"
    config.write_text(
        "[sim]\nmax_steps = 200\n[demos]\nepisodes = 7\nseed = 3\n[demos.expert]\nhome_lane = 1\n"
    )
    args = build_parser().parse_args(["demos", "--config", str(config), "--style.pass_distance", "30"])
    params, style, episodes, seed = resolve(args)
    assert (params.max_steps, episodes, seed) == (200, 7, 3)
    assert (style.home_lane, style.pass_distance) == (1, 30.0)
    args = build_parser().parse_args(["demos", "check", "--config", str(config), "--set", "demos.seed=4"])
    assert resolve(args)[2:] == (1000, 4)  # check rolls out 1,000 episodes unless told otherwise
    args = build_parser().parse_args(["demos", "generate", "--episodes", "5"])
    assert resolve(args) == (SimParams(), ScriptedStyle(), 5, 0)
