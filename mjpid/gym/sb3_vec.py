"""A Stable-Baselines3 `VecEnv` over mjpid's native vector environments: SB3's PPO or SAC
train on E environments of one process and one batched plant.

    from mjpid.gym.sb3_vec import make_sb3_vec_env
    venv = make_sb3_vec_env("mjpid/GainTuning-v0", 16, task="square", random_init=True)
    stable_baselines3.PPO("MlpPolicy", venv).learn(100_000)

`NativeVecEnv` translates `mjpid.gym.vector`'s Gymnasium `VectorEnv` (same-step
autoreset, the last observation in `infos["final_obs"]`) into SB3's VecEnv API, as SB3's
`DummyVecEnv` does for a list of single environments: `step_wait` returns (E, k)
float32 observations, float32 rewards (E,), dones = terminated | truncated, and one info
dict per environment with "TimeLimit.truncated" and, where an episode ended,
"terminal_observation" and "termination" (why it ended, as the single environment's last
info says). Seeds: `seed(s)` then `reset()` seeds environment i with s + i, which is
what `DummyVecEnv` does with the single environments; environment i then flies the
episodes the single environment flies (tests/test_sb3_vec.py). The environments share
one set of attributes (one vector environment): `get_attr` returns the vector
environment's, `set_attr` and `env_method` are refused in one line.

Needs `pip install 'mjpid[sb3]'` (imported only when asked for).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from mjpid.errors import ConfigError
from mjpid.gym.sb3 import INSTALL_HINT

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError:
    raise ConfigError(
        f"the SB3 vector environment needs Stable-Baselines3, which is not installed "
        f"({INSTALL_HINT})"
    ) from None


class NativeVecEnv(VecEnv):
    """SB3's `VecEnv` over one native mjpid vector environment (`mjpid.gym.vector`)."""

    def __init__(self, venv: gymnasium.vector.VectorEnv):
        """venv: e.g. gymnasium.make_vec(id, num_envs=E, vectorization_mode=
        "vector_entry_point"); closed with this one."""
        self.venv = venv
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self):
        """Every environment's first observation, shape=(E, k) float32 (seeded by the
        seeds `seed` set, used once; options are refused: the environments take none)."""
        if any(self._options):
            raise ConfigError("mjpid's vector environments take no reset options")
        seeds = self._seeds
        if all(s is None for s in seeds):
            obs, _ = self.venv.reset()
        elif any(s is None for s in seeds):
            raise ConfigError("seed every environment or none")
        else:
            obs, _ = self.venv.reset(seed=[int(s) for s in seeds])
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        """(observations (E, k) float32, rewards (E,) float32, dones (E,) bool, infos)."""
        if self._actions is None:
            raise ConfigError("call step_async(actions) before step_wait()")
        obs, rewards, terminated, truncated, extra = self.venv.step(self._actions)
        self._actions = None
        dones = np.logical_or(terminated, truncated)
        infos: list[dict[str, Any]] = [
            {"TimeLimit.truncated": bool(truncated[i] and not terminated[i])}
            for i in range(self.num_envs)
        ]
        for i in np.nonzero(dones)[0]:
            infos[i]["terminal_observation"] = extra["final_obs"][i]
            infos[i]["termination"] = extra["termination"][i]
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [int(indices)] if np.isscalar(indices) else [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The vector environment's attribute, once per environment asked for."""
        value = getattr(self.venv.unwrapped, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise ConfigError(
            f"cannot set '{attr_name}' per environment: the E environments are one vector "
            "environment (set it on NativeVecEnv.venv)"
        )

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        raise ConfigError(
            f"cannot call '{method_name}' per environment: the E environments are one "
            "vector environment (call it on NativeVecEnv.venv)"
        )

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        """No environment is a wrapped single environment."""
        return [False for _ in self._indices(indices)]


def make_sb3_vec_env(env_id: str, num_envs: int, **kwargs) -> NativeVecEnv:
    """`NativeVecEnv` over gymnasium.make_vec(env_id, num_envs, "vector_entry_point",
    **kwargs) (env_id: mjpid/GainTuning-v0 or mjpid/RotorThrust-v0; kwargs: the
    environments' own, e.g. task, scenario, random_init)."""
    import mjpid.gym  # noqa: F401  (registers the ids)

    venv = gymnasium.make_vec(
        env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    return NativeVecEnv(venv)
