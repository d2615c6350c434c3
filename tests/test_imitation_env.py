"""irldrive's env under gymnasium 0.29, in the venv of `make bench-imitation` (imitation 1.0 pins
gymnasium 0.29 and Stable-Baselines3 2.2): Gymnasium's and SB3's checkers, reset/step shapes,
`gymnasium.make`, the vector env's one-line error, and the peer benchmark's `CallbackPolicy` (an
irldrive network acting through `jax.pure_callback` drives exactly as it does natively).

The checks run in that venv's Python in a subprocess; the tests skip where the venv is absent."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYTHON = ROOT / ".venv-imitation" / "bin" / "python"

pytestmark = pytest.mark.skipif(
    not PYTHON.exists(), reason="no .venv-imitation (make bench-imitation builds it)"
)


def run_in_venv(code: str) -> str:
    """Run `code` in the imitation venv's Python from the repository root; its stdout."""
    env = {
        **os.environ,
        "IRLDRIVE_CPU_THREADS": "1",
        "OMP_NUM_THREADS": "1",
        "SDL_VIDEODRIVER": "dummy",
    }
    proc = subprocess.run(
        [str(PYTHON), "-c", textwrap.dedent(code)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_env_under_gymnasium_029() -> None:
    out = run_in_venv(
        """
        import gymnasium as gym
        import numpy as np
        from gymnasium.utils.env_checker import check_env

        assert gym.__version__.startswith("0.29."), gym.__version__
        import irldrive.envs
        from irldrive.envs import ENV_ID, HighwayEnv

        for backend in ("twin", "jax"):
            env = gym.make(ENV_ID, backend=backend)
            assert isinstance(env.unwrapped, HighwayEnv)
            check_env(env.unwrapped, skip_render_check=True)
            obs, info = env.reset(seed=3)
            assert obs.shape == (208,) and obs.dtype == np.float32 and obs.sum() == 13
            assert set(info) == {"sensor_distances", "ego", "cars", "lane", "lateral_offset", "collision"}
            obs2, reward, terminated, truncated, info = env.step(0)
            assert obs2.shape == (208,) and isinstance(reward, float)
            assert isinstance(terminated, bool) and isinstance(truncated, bool)
        a, b = HighwayEnv(), HighwayEnv(backend="jax")
        oa, _ = a.reset(seed=5)
        ob, _ = b.reset(seed=5)
        for t in range(40):
            np.testing.assert_array_equal(oa, ob)
            oa, *_ = a.step(t % 3)
            ob, *_ = b.step(t % 3)

        from stable_baselines3.common.env_checker import check_env as sb3_check
        sb3_check(HighwayEnv(), warn=True)
        print("ok")
        """
    )
    assert out.strip().endswith("ok")


def test_vector_env_is_a_clear_error_under_gymnasium_029() -> None:
    out = run_in_venv(
        """
        import gymnasium as gym
        import irldrive.envs

        for attempt in (
            lambda: irldrive.envs.HighwayVectorEnv,
            lambda: gym.make_vec(irldrive.envs.ENV_ID, num_envs=2, vectorization_mode="custom"),
        ):
            try:
                attempt()
            except ImportError as e:
                print(e)
            else:
                raise AssertionError("no error")
        """
    )
    lines = out.strip().splitlines()
    assert len(lines) == 2
    assert all("needs gymnasium>=1.0" in line and "0.29" in line for line in lines)


def test_callback_policy_drives_as_the_native_policy() -> None:
    """benchmarks/imitation_peer.py scores SB3 policies through `CallbackPolicy`; an irldrive
    Q-network through it gives the same episodes as the native greedy rollout."""
    run_in_venv(
        """
        import sys
        import jax
        import numpy as np

        sys.path.insert(0, "benchmarks")
        from imitation_peer import CallbackPolicy, q_act
        from irldrive.eval.evaluation import evaluate
        from irldrive.rl.network import init_q_network
        from irldrive.sim.params import SimParams

        p = SimParams(max_steps=60)
        q = init_q_network(
            jax.random.key(0), n_features=p.n_features, n_actions=3, hidden=(16,), n_bins=p.n_bins
        )
        cb = CallbackPolicy(p)
        cb.act = q_act(q, p)
        native = evaluate(q, p, episodes=12, seed=11)
        via = evaluate(cb.policy, p, episodes=12, seed=11)
        np.testing.assert_array_equal(native.lengths, via.lengths)
        np.testing.assert_array_equal(native.collisions, via.collisions)
        np.testing.assert_allclose(native.mus, via.mus, rtol=0, atol=1e-12)
        """
    )
