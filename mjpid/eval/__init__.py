"""Recording and scoring an episode: `rollout` (the trajectory, the episode loop) and
`metrics` (every tracking metric mjpid reports)."""
