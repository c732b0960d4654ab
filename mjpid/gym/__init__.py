"""Gymnasium environments of mjpid, registered on import (see `mjpid.gym.envs`).

    import gymnasium, mjpid.gym
    env = gymnasium.make("mjpid/GainTuning-v0", task="square", backend="mujoco")

`gymnasium.make("mjpid.gym:GainTuning-v0")` works with no import: Gymnasium imports the
module named before the colon, then looks up the bare id, so the ids are registered both
with and without the "mjpid/" namespace.
"""

from __future__ import annotations

import gymnasium

from mjpid.gym.envs import GainTuningCore, GainTuningEnv, RotorThrustCore, RotorThrustEnv

ENV_IDS = {
    "GainTuning-v0": "mjpid.gym.envs:GainTuningEnv",
    "RotorThrust-v0": "mjpid.gym.envs:RotorThrustEnv",
}
#: Native vector versions on the batched plant (`mjpid.gym.vector`), for
#: gymnasium.make_vec(id, num_envs=E, vectorization_mode="vector_entry_point").
VECTOR_IDS = {
    "GainTuning-v0": "mjpid.gym.vector:GainTuningVectorEnv",
    "RotorThrust-v0": "mjpid.gym.vector:RotorThrustVectorEnv",
}

for _name, _entry in ENV_IDS.items():
    for _env_id in (f"mjpid/{_name}", _name):
        if _env_id not in gymnasium.registry:  # importing twice (e.g. reload) is fine
            # No max_episode_steps: the task truncates at its own time limit.
            gymnasium.register(id=_env_id, entry_point=_entry, vector_entry_point=VECTOR_IDS[_name])

__all__ = [
    "ENV_IDS",
    "VECTOR_IDS",
    "GainTuningCore",
    "GainTuningEnv",
    "RotorThrustCore",
    "RotorThrustEnv",
]
