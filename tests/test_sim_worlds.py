"""Worlds: the shipped ones keep the feature space and drive; custom specs parse; bad specs are
one-line errors naming the spec."""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irldrive.errors import UserError
from irldrive.sim.dense_traffic import harder_traffic
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import random_policy, rollout_episodes
from irldrive.sim.scenarios import random_scenarios
from irldrive.sim.worlds import WORLDS, resolve_world, resolve_worlds, world_names

BASE = SimParams()
SIM_FIELDS = {f.name for f in dataclasses.fields(SimParams)}


def test_the_shipped_worlds_and_their_settings() -> None:
    assert world_names() == ("paper", "fast", "gentle_steering", "dense", "narrow")
    worlds = {w.name: w for w in resolve_worlds(",".join(world_names()), BASE)}
    for world in worlds.values():
        assert world.params.n_features == BASE.n_features == 208
        assert world.params.sensor_angles_deg == BASE.sensor_angles_deg
        assert WORLDS[world.name].description
    assert worlds["paper"].params == BASE and worlds["paper"].overrides == ()
    assert worlds["fast"].overrides == (("speed", 20.0),)
    assert worlds["gentle_steering"].params.steer_angle == pytest.approx(math.pi / 18)
    assert worlds["dense"].params == harder_traffic(BASE)
    assert worlds["narrow"].overrides == (("lane_width", 3.5),)
    # a world lays its changes over the base it is given, and reads back from its spec
    base = SimParams(max_steps=50)
    assert resolve_world("fast", base).params == dataclasses.replace(base, speed=20.0)
    dense = resolve_world("dense", base)
    assert resolve_world(dense.spec.replace("dense:", "again:"), base).params == dense.params


def test_a_custom_spec_sets_simulator_fields_as_toml() -> None:
    world = resolve_world("mine:sim.speed=18,sim.car_speed_max=13", BASE)
    assert world.name == "mine"
    assert world.params == dataclasses.replace(BASE, speed=18.0, car_speed_max=13.0)
    assert world.overrides == (("speed", 18.0), ("car_speed_max", 13.0))
    assert world.describe() == "mine (speed=18.0, car_speed_max=13.0)"
    same = resolve_world(f"mine:sim.sensor_angles_deg={list(BASE.sensor_angles_deg)}", BASE)
    assert same.overrides == ()  # the same angles, written out: the feature space is kept
    assert resolve_world("t:sim.passed_cars_leave=false", BASE).params.passed_cars_leave is False
    worlds = resolve_worlds("fast, mine:sim.speed=18,sim.dt=0.05 ,dense", BASE)
    assert [w.name for w in worlds] == ["fast", "mine", "dense"]
    assert worlds[1].params.dt == 0.05


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nowhere", "unknown (shipped: paper, fast"),
        ("mine:", "no overrides"),
        ("mine:sim.no_such_field=1", "unknown key 'no_such_field'"),
        ("mine:speed=18", "must set a simulator field"),
        ("mine:sim.speed", "is not sim.field=value"),
        ("mine:sim.speed=18,sim.speed=19", "set twice"),
        ("mine:sim.speed=-1", "SimParams.speed must be a positive"),
        ("mine:sim.speed=fast", "sim.speed: expected a number"),
        ("mine:sim.car_speed_max=16", "car_speed_max must lie in"),
        ("mine:sim.n_bins=32", "changes the feature space (208 -> 416 features)"),
        ("mine:sim.sensor_targets=" + str(["cars"] * 13).replace("'", '"'), "sensor_targets"),
        ("mine:sim.sensor_angles_deg=" + str([0.0] * 13), "changes the feature space (sensor_angles"),
        ("fast:sim.speed=18", "is a shipped world"),
        ("my world:sim.speed=18", "must be a word"),
    ],
)
def test_a_bad_world_is_a_one_line_error_naming_it(spec: str, message: str) -> None:
    with pytest.raises(UserError) as e:
        resolve_world(spec, BASE)
    text = str(e.value)
    assert text.startswith(f"world {spec!r}") and message in text and "\n" not in text


def test_a_shipped_world_the_base_cannot_take_is_an_error() -> None:
    with pytest.raises(UserError, match=r"world 'narrow'.*car_width"):
        resolve_world("narrow", SimParams(car_width=3.6))


@pytest.mark.parametrize(("specs", "message"), [("", "expected a comma"), ("fast,fast", "named twice")])
def test_a_bad_world_list_is_an_error(specs: str, message: str) -> None:
    with pytest.raises(UserError, match=message):
        resolve_worlds(specs, BASE)


@settings(max_examples=40, deadline=None)
@given(st.from_regex(r"[a-z][a-z_]{0,15}", fullmatch=True).filter(lambda s: s not in SIM_FIELDS))
def test_a_field_simulator_params_lacks_is_named(field: str) -> None:
    spec = f"mine:sim.{field}=1"
    with pytest.raises(UserError) as e:
        resolve_world(spec, BASE)
    assert str(e.value).startswith(f"world {spec!r}") and repr(field) in str(e.value)


def test_a_short_rollout_runs_in_the_worlds_that_change_the_road_or_the_traffic() -> None:
    # Each world compiles its own rollout (SimParams are static), some seconds each: the two whose
    # roads or traffic differ drive here; `fast` and `gentle_steering` set one scalar of the car's
    # motion (their params are checked above), and the transfer benchmark's test drives a custom world.
    for world in resolve_worlds("narrow,dense", SimParams(max_steps=12)):
        k_init, k_run = jax.random.split(jax.random.key(0))
        out = rollout_episodes(random_policy, k_run, random_scenarios(k_init, 2, world.params), world.params)
        assert out.bins.shape == (2, 13, 13), world.name
        assert np.all(np.asarray(out.length) >= 1)
