"""A3C- and A2C-trained adaptive PID (the paper's Sections III-IV).

- `nets`: self-tuning, system-identification actor and critic nets, four axes batched
- `objectives`: rewards and losses of the objectives (paper, tracking, return, horizon)
- `agent`: the adaptive PID controller and its transitions
- `a3c`, `a2c`: the two training algorithms; `train`: run folders, resume, Ctrl-C
- `checkpoint`: saving, loading, and flying a checkpoint
"""
