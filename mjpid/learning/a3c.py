"""A3C (the paper's Algorithm 1): W worker processes, global nets in shared memory.

This is the `mp` engine (one machine); `mjpid.learning.ray_engine` runs the same workers
(`A3CWorker`, `apply_gradients`) as Ray actors.

Each worker has its own environment and seed and a local copy of the nets. It syncs
the local copy from the global nets, flies L control steps, computes the L-step losses
on its local copy (with `envs` E > 1: a worker flies E environments in lockstep on one
batched plant, `mjpid.learning.lockstep`, and each update is over the L steps of all E), copies the gradients into the global nets' .grad (explicitly, every
update: since PyTorch 2.0 zero_grad() sets grads to None, which silently breaks the
classic `shared._grad = local.grad` aliasing), and steps the shared Adam under a lock.

Gradients are computed asynchronously; only the optimiser step is serialised, so the
step count is exact and equal to the number of updates. Runs are not bit-for-bit
reproducible: the interleaving of the workers' updates depends on the OS scheduler.

A worker that raises sends its traceback and the run stops with it; a worker that dies
(killed, crashed) is noticed within half a second, even while the others keep reporting,
and the run stops with an error. Workers leave signals to the main process (Ctrl-C,
SIGTERM and SIGHUP stop the run through it) and end on their own within half a second
when it dies, however it dies (kill -9 included): the kernel's parent-death signal on
Linux, and a watch of the parent's pid everywhere.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import queue as queue_lib
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable

import torch
import torch.multiprocessing as mp

from mjpid.errors import TrainingError
from mjpid.learning.agent import AdaptivePID
from mjpid.learning.config import usable_cpus
from mjpid.learning.episodes import Stopped, episode_summary, learning_episode
from mjpid.learning.lockstep import fly_round
from mjpid.learning.lr_schedule import apply_factor
from mjpid.learning.nets import AgentNets
from mjpid.learning.optim import make_optimizer
from mjpid.learning.run_folder import RunState, make_batched_env, make_env
from mjpid.learning.shared_adam import SharedAdam

POLL_S = 0.5
"""Longest wait of the main process for a message, and of a worker watching its parent, s."""
JOIN_TIMEOUT_S = 20.0
#: prctl(2) option: the signal this process gets when its parent dies (Linux).
PR_SET_PDEATHSIG = 1
#: Exit status of a worker that ended because the main process died.
ORPHAN_EXIT = 3


def make_shared_optimizer(nets: AgentNets, config) -> SharedAdam:
    """The global Adam (shared state) over the global nets."""
    return make_optimizer(nets, config.agent, SharedAdam)


def push_gradients(global_nets: AgentNets, local_nets: AgentNets) -> None:
    """Copy the local gradients into the global parameters' .grad (a fresh tensor each time)."""
    set_gradients(global_nets, [p.grad for p in local_nets.parameters()])


def set_gradients(global_nets: AgentNets, grads) -> None:
    """Gradients in parameter order (None: zeros) become the global parameters' .grad."""
    for g, grad in zip(global_nets.parameters(), grads, strict=True):
        g.grad = torch.zeros_like(g) if grad is None else grad.detach().clone()


def apply_gradients(global_nets: AgentNets, optimizer, grads, lr: tuple | None = None) -> None:
    """One global update from a worker: its (clipped) gradients in parameter order
    (`set_gradients`), an optimiser step, the .grad cleared. Both engines' parameter
    servers call this. lr: (AgentConfig, factor), the learning rates to step at (the
    run's `RunState.lr_factor`, which the `mp` workers read from shared memory); None:
    the optimiser's as they are."""
    if lr is not None:
        apply_factor(optimizer, *lr)
    set_gradients(global_nets, grads)
    optimizer.step()
    for g in global_nets.parameters():
        g.grad = None


@torch.no_grad()
def pull_weights(local_nets: AgentNets, global_nets: AgentNets) -> None:
    for l, g in zip(local_nets.parameters(), global_nets.parameters(), strict=True):
        l.copy_(g)


class A3CWorker:
    """One A3C worker: its own environment (or E of them), seed, local nets and agent
    (both engines).

    `exchange(local)` is the engine's half of an update: called with the local nets
    holding this rollout's clipped gradients, it applies them to the global nets and
    copies the fresh global weights into `local` (Algorithm 1: synchronise before the
    next rollout). The worker's seeds depend on its index and on the episode count when
    it started (`first_episode`), so a resumed or restarted worker flies new draws;
    environment j of worker i is seeded seed + i E + j + 1000 first_episode.
    """

    def __init__(self, index: int, config, design, first_episode: int, nthread: int | None = None):
        """nthread: the rollout threads of the E vehicles (0: this thread; None: the
        cores shared out among the workers, the `mp` engine's)."""
        torch.set_num_threads(1)
        torch.manual_seed(config.seed + 1000 * (index + 1) + first_episode)
        self.config = config
        seed = config.seed + index * config.envs + 1000 * first_episode
        self.local = AgentNets.for_config(config.agent)
        self.batch = None
        if config.envs > 1:
            # The workers share the cores: each steps its own vehicles on its own thread.
            if nthread is None:
                many = usable_cpus() > config.workers
                nthread = max(usable_cpus() // config.workers, 1) if many else 0
            self.batch = make_batched_env(config, seed=seed, num_envs=config.envs, nthread=nthread)
            params, dt = self.batch.params, self.batch.control_timestep
        else:
            self.env = make_env(config, seed=seed)
            params, dt = self.env.physics.params, self.env.control_timestep()
        self.agent = AdaptivePID(
            params, self.local, config.agent, dt, n_envs=config.envs, design=design, seed=seed
        )

    def _update(self, exchange: Callable[[AgentNets], None]):
        """update(flush) of a learning episode: the local losses, their clipped gradients
        exchanged for the global weights."""
        local, agent = self.local, self.agent

        def update(flush: bool):
            terms = agent.next_losses(flush)
            if terms is None:
                return None
            local.zero_grad(set_to_none=True)
            terms.total.backward()
            torch.nn.utils.clip_grad_norm_(local.parameters(), self.config.agent.grad_clip)
            exchange(local)
            return terms

        return update

    def episode(
        self,
        exchange: Callable[[AgentNets], None],
        should_stop: Callable[[], bool] | None = None,
    ) -> dict:
        """Fly one learning episode, an update every L steps; its `episode_summary`."""
        update = self._update(exchange)
        episode, stats = learning_episode(self.env, self.agent, update, should_stop=should_stop)
        return episode_summary(episode, self.env, stats)

    def episodes(
        self,
        exchange: Callable[[AgentNets], None],
        n: int,
        should_stop: Callable[[], bool] | None = None,
    ) -> list[dict]:
        """Fly n learning episodes (n <= E; in lockstep when E > 1); their summaries."""
        if self.batch is None:
            return [self.episode(exchange, should_stop) for _ in range(n)]
        stop = should_stop or (lambda: False)
        episodes, stats = fly_round(self.batch, self.agent, n, self._update(exchange), stop)
        view = self.batch.episode_view(0)
        return [episode_summary(e, view, stats) for e in episodes]


@contextlib.contextmanager
def holding(lock, give_up: Callable[[], None]):
    """Hold the shared `lock`; while waiting for it, call give_up() every POLL_S (it
    raises to stop waiting: a process killed while holding the lock never releases it)."""
    while not lock.acquire(timeout=POLL_S):
        give_up()
    try:
        yield
    finally:
        lock.release()


def exit_with_parent(parent: int) -> None:
    """End this process as soon as `parent` (the pid it was started by) is no longer its
    parent: SIGKILL from the kernel on Linux, and a daemon thread polling os.getppid()
    every POLL_S (portable, and covers a parent that died before prctl was called)."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)  # on failure the poll still ends us

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(POLL_S)
        os._exit(ORPHAN_EXIT)  # no cleanup: nothing of the run lives here, and a queue
        # feeder blocked on a full pipe would otherwise keep the process alive

    threading.Thread(target=watch, name="mjpid-parent-watch", daemon=True).start()


def worker_main(
    index,
    config,
    design,
    global_nets,
    optimizer_state,
    claimed,
    lock,
    stop,
    messages,
    first_episode,
    parent,
    lr_factor,
):
    """One A3C worker (runs in its own process; `parent` is the main process's pid;
    `lr_factor` the shared `RunState.lr_factor`)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)  # the main process stops the run (and us)
    exit_with_parent(parent)

    def stopped() -> bool:
        return bool(stop.value)

    def stopping() -> None:
        if stop.value:
            raise Stopped

    try:
        worker = A3CWorker(index, config, design, first_episode)
        pull_weights(worker.local, global_nets)
        optimizer = make_shared_optimizer(global_nets, config).adopt(optimizer_state)

        def exchange(local: AgentNets) -> None:
            grads = [p.grad for p in local.parameters()]
            with holding(lock, stopping):
                apply_gradients(global_nets, optimizer, grads, (config.agent, lr_factor.value))
            pull_weights(local, global_nets)

        while not stopped():
            with holding(lock, stopping):  # up to E episodes at a time
                if claimed.value >= config.episodes:
                    break
                n = min(config.envs, config.episodes - claimed.value)
                claimed.value += n
            for summary in worker.episodes(exchange, n, should_stop=stopped):
                messages.put(("episode", index, summary))
        messages.put(("done", index, None))
    except Stopped:
        messages.put(("done", index, None))
    except BaseException:  # report everything, then exit non-zero
        messages.put(("error", index, traceback.format_exc()))
        sys.exit(1)
    finally:
        if stopped():  # the main process reads no more; a worker killed while writing
            messages.cancel_join_thread()  # may hold the queue's lock: do not wait on it


def train_a3c(state: RunState, *, log, checkpoint, should_stop) -> None:
    """Run W workers until the run's episode budget is spent (see module docstring)."""
    config = state.config
    ctx = mp.get_context("spawn")
    optimizer: SharedAdam = state.optimizer
    state.nets.share_memory()
    optimizer.share_memory()
    # Lock-free shared values: a worker killed while holding a lock would hang the rest
    # (claimed is guarded by `lock`, which is only ever waited on through `holding`).
    claimed = ctx.RawValue("i", state.episodes)
    lock = ctx.Lock()
    stop = ctx.RawValue("b", 0)
    lr_factor = ctx.RawValue("d", state.lr_factor)  # written here, read by the workers
    messages = ctx.Queue()
    procs = [
        ctx.Process(
            target=worker_main,
            args=(
                i,
                config,
                state.design,
                state.nets,
                optimizer.shared_state(),
                claimed,
                lock,
                stop,
                messages,
                state.episodes,
                os.getpid(),
                lr_factor,
            ),
            name=f"mjpid-a3c-worker-{i}",
            daemon=True,
        )
        for i in range(config.workers)
    ]
    for p in procs:
        p.start()
    running = set(range(config.workers))

    def check_workers() -> None:
        for i in sorted(running):
            code = procs[i].exitcode
            if code not in (None, 0):
                stop.value = 1
                _raise_for_dead_worker(i, code, messages)

    state.exclusive = lambda: holding(lock, check_workers)
    try:
        while running:
            try:
                kind, index, payload = messages.get(timeout=POLL_S)
            except queue_lib.Empty:
                kind = None
            if kind == "episode":
                state.episodes += 1
                state.updates = int(optimizer.steps()[0])
                log(index, payload)
                lr_factor.value = state.lr_factor
                if state.episodes - state.last_checkpoint >= config.checkpoint_every:
                    with holding(lock, check_workers):
                        checkpoint()
            elif kind == "error":
                raise TrainingError(f"A3C worker {index} failed:\n{payload.rstrip()}")
            elif kind == "done":
                running.discard(index)
            if should_stop():
                raise Stopped
            check_workers()  # every pass, not only when the queue is empty: others may
            # keep reporting
    finally:
        state.exclusive = contextlib.nullcontext
        stop.value = 1
        deadline = time.monotonic() + JOIN_TIMEOUT_S
        while any(p.is_alive() for p in procs) and time.monotonic() < deadline:
            with contextlib.suppress(queue_lib.Empty):  # drain: no worker waits on a full pipe
                messages.get(timeout=0.1)
        for p in procs:
            if p.is_alive():
                p.kill()  # workers ignore SIGTERM
                p.join(timeout=5)
        state.updates = int(optimizer.steps()[0])


def _raise_for_dead_worker(index: int, code: int, messages) -> None:
    """A worker exited non-zero: report its traceback if it sent one, else that it died.

    Its messages are in the pipe by now (a process flushes its queue before it exits);
    the others' are read past, for at most a second.
    """
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        try:
            kind, sender, payload = messages.get(timeout=0.1)
        except queue_lib.Empty:
            break
        if kind == "error":
            raise TrainingError(f"A3C worker {sender} failed:\n{payload.rstrip()}")
    how = f"signal {-code}" if code < 0 else f"exit code {code}"
    raise TrainingError(f"A3C worker {index} died ({how}) without reporting; the run stopped")
