"""A3C- and A2C-trained adaptive PID (the paper's Sections III-IV). The contract of the
layer, and its modules: `mjpid/learning/README.md`.

- `nets`: self-tuning, system-identification actor and critic nets, the axes batched
- `objectives`: rewards and losses of the objectives (paper, tracking, return, horizon)
- `agent`: the adaptive PID controller and its transitions
- `a3c`, `a2c`, `ray_engine`: the training algorithms and engines; `train`: runs, resume,
  Ctrl-C; `run_folder`: the run folder and its metrics log
- `checkpoint`: saving, loading, and flying a checkpoint
"""
