"""The Ray engine (`--engine ray`): A3C workers as Ray actors, independent runs as Ray tasks.

A3C (`train_ray`): the driver is the parameter server. It holds the global nets and the
Adam (`RunState.nets`, `.optimizer`, as the `mp` engine's main process does); each of
the W workers is a Ray actor (one CPU, placed by Ray's scheduler, so W may exceed one
machine's cores on a cluster) holding an `A3CWorker`: its own environment, or E of them
(`--envs E`: flown in lockstep on its own batched plant, on the actor's thread, each
update over the L steps of all E, as the `mp` engine's workers), seed and local nets,
flying in a thread of the actor. Per update the worker sends its clipped gradient (one
flat float64 vector) and waits; the driver, waiting on every worker at once
(`ray.wait`), applies each gradient as it arrives (`apply_gradients`, the same step as
the `mp` engine) and sends the fresh weights (one flat vector) back to that worker
only. Before each round of up to E episodes a worker asks the driver for them (the
episode budget is counted in one place; the driver grants min(E, what is left)) and
hands in the summaries of the round it finished, which the driver logs and checkpoints
one by one exactly as the `mp` engine does (a round in flight when the run stops is not
counted).

A worker actor that dies (killed, node lost) or sends nothing for `STALL_S` is
replaced by a new actor built from the current global weights, up to `max_restarts`
times in a run (the episode it was flying is flown again); past that the run stops with
one line. A worker that raises, or whose actor fails to start, stops the run with its
traceback.

Sweeps (`map_tasks`): independent jobs as Ray tasks (torch on one thread each), results
in job order. Files are read and written at the paths the driver names, so on a cluster
the run and output folders (and any files a controller spec names) must be on a file
system every node mounts at the same path.
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import socket
import sys
import threading
import time
import traceback
import uuid
from collections.abc import Callable, Iterator

import numpy as np
import torch

from mjpid.errors import ConfigError, MjpidError, TrainingError
from mjpid.learning.config import ENGINES
from mjpid.stopping import interrupts_raise, signals_between_waits

RAY_INSTALL = "pip install 'mjpid[ray]'"
#: Longest wait of the driver between looks at Ctrl-C and at stalled workers, s.
POLL_S = 0.5
#: A worker that sends nothing for this long (start-up included) is taken for lost, s.
STALL_S = 120.0
DEFAULT_MAX_RESTARTS = 3
#: Longest wait for a cluster's address to accept a connection, s.
PROBE_S = 10.0
#: How long stopped sweep tasks get to save on the way out before their processes are
#: killed, s.
CANCEL_GRACE_S = 30.0
#: Prefix of the worker actors' names (then the run's token, the index, the generation).
ACTOR_PREFIX = "mjpid-a3c-"


def require_ray():
    """The `ray` module, or `ConfigError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(
            f"--engine ray needs Ray, which is not installed; install it with: {RAY_INSTALL}"
        ) from None
    return ray


def check_engine(engine: str, address: str | None, algo: str | None = None) -> None:
    """Refuse (one line) an unknown engine, --address without --engine ray, A2C on Ray,
    a missing Ray and a cluster address nothing answers at."""
    if engine not in ENGINES:
        raise ConfigError(f"unknown engine '{engine}'; choose from: {', '.join(ENGINES)}")
    if address is not None and engine != "ray":
        raise ConfigError("--address names a Ray cluster: it needs --engine ray")
    if engine == "ray" and algo == "a2c":
        raise ConfigError(
            "--engine ray runs A3C workers as Ray actors; A2C steps its environments in one "
            "process (use the default engine, or sweep A2C runs as Ray tasks)"
        )
    if engine == "ray":
        require_ray()
        if address is not None:
            _probe(address)  # before any folder is made


#: Niceness a local Ray instance's workers add to the driver's (Ray's RAY_worker_niceness;
#: its default is 15). An environment that sets RAY_worker_niceness keeps its value.
WORKER_NICENESS = 0


@contextlib.contextmanager
def connected(address: str | None = None, num_cpus: int | None = None) -> Iterator:
    """Ray, connected for the block. An existing connection is used and left open; else
    `ray.init(address)` (None: a new local instance with `num_cpus` CPUs, default the
    machine's), shut down at the end. Ray's own SIGTERM handler is not kept: the
    trainers handle the stop signals. A local instance's workers run at the driver's
    priority (`WORKER_NICENESS`): Ray's default, 15 nicer than the driver, starves the
    training beside any other job (a study under `nice -n 10` trained at nice 19)."""
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    if address is not None:
        _probe(address)
    main = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if main else None
    niceness = {} if address is not None else {"RAY_worker_niceness": str(WORKER_NICENESS)}
    try:
        with _environ_default(niceness):  # read by the raylet ray.init starts
            ray.init(
                address=address,
                num_cpus=num_cpus if address is None else None,
                include_dashboard=False,
                logging_level="warning",
            )
    except (ConnectionError, ValueError, RuntimeError) as exc:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"cannot start or reach {where}: {first}") from None
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)
    try:
        yield ray
    finally:
        ray.shutdown()


@contextlib.contextmanager
def _environ_default(values: dict[str, str]) -> Iterator:
    """The environment variables in `values` that are not set, set for the block."""
    added = {k: v for k, v in values.items() if k not in os.environ}
    os.environ.update(added)
    try:
        yield
    finally:
        for key in added:
            os.environ.pop(key, None)


def _probe(address: str) -> None:
    """Refuse (one line) a host:port nothing listens on: ray.init would retry it for
    minutes. 'auto' and addresses without a port are left to Ray (they fail fast)."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_S).close()
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise ConfigError(
            f"no Ray cluster answers at {address} ({why}); start one with `ray start --head` "
            "and pass the address it prints"
        ) from None


def session(engine: str, address: str | None = None, num_cpus: int | None = None):
    """`connected(...)` for the Ray engine, nothing for `mp`."""
    return connected(address, num_cpus) if engine == "ray" else contextlib.nullcontext()


# ------------------------------------------------------------------------------------
# A3C
def flat_weights(nets) -> np.ndarray:
    """Every parameter in order, one flat vector (float64, 8 bytes a parameter)."""
    return torch.nn.utils.parameters_to_vector(nets.parameters()).detach().numpy().copy()


def flat_gradients(nets) -> np.ndarray:
    """Every parameter's .grad in order (zeros where None), one flat vector."""
    parts = [
        torch.zeros_like(p).reshape(-1) if p.grad is None else p.grad.detach().reshape(-1)
        for p in nets.parameters()
    ]
    return torch.cat(parts).numpy().copy()


def unflatten(nets, flat: np.ndarray) -> list[torch.Tensor]:
    """A flat vector cut into tensors shaped like `nets`' parameters."""
    vector = torch.tensor(np.asarray(flat))  # a copy: Ray hands in read-only arrays
    params = list(nets.parameters())
    total = sum(p.numel() for p in params)
    if vector.shape != (total,):
        raise TrainingError(f"a worker sent {vector.numel()} values for {total} parameters")
    out, at = [], 0
    for p in params:
        out.append(vector[at : at + p.numel()].view_as(p))
        at += p.numel()
    return out


@torch.no_grad()
def load_flat(nets, flat: np.ndarray) -> None:
    for p, value in zip(nets.parameters(), unflatten(nets, flat), strict=True):
        p.copy_(value)


class WorkerActor:
    """One A3C worker in a Ray actor. Its episodes run in a thread that talks to the
    driver through two queues: every message it posts ("claim", the summaries of the
    last round's episodes, a list, or None before the first), ("gradient", flat vector),
    ("done", None), ("error", traceback) is returned by the driver's next `start()` /
    `reply()` call, and the driver's answer (the number of episodes granted, 0 to E,
    0: stop; fresh weights) comes in with the call after it."""

    def __init__(self, index: int, config, design, first_episode: int, weights: np.ndarray):
        from mjpid.learning.a3c import A3CWorker

        self._inbox: queue.Queue = queue.Queue()
        self._outbox: queue.Queue = queue.Queue()
        # one CPU per actor: its E vehicles step on the actor's own thread
        self._worker = A3CWorker(index, config, design, first_episode, nthread=0)
        load_flat(self._worker.local, weights)
        self._thread = threading.Thread(target=self._main, name=f"mjpid-a3c-{index}", daemon=True)
        self._thread.start()

    def start(self):
        """The worker's first message."""
        return self._outbox.get()

    def reply(self, answer):
        """Answer the last message; the next one."""
        self._inbox.put(answer)
        return self._outbox.get()

    def _ask(self, message):
        self._outbox.put(message)
        return self._inbox.get()

    def _exchange(self, local) -> None:
        load_flat(local, self._ask(("gradient", flat_gradients(local))))

    def _main(self) -> None:
        try:
            summaries = None
            while n := int(self._ask(("claim", summaries))):
                summaries = self._worker.episodes(self._exchange, n)
            self._outbox.put(("done", None))
        except BaseException:  # the driver stops the run with it
            self._outbox.put(("error", traceback.format_exc()))


def train_ray(
    state, *, log, checkpoint, should_stop, max_restarts: int = DEFAULT_MAX_RESTARTS
) -> None:
    """Run W worker actors until the run's episode budget is spent (see module docstring).
    Ray must be connected (`connected`)."""
    import ray
    from ray.exceptions import RayActorError

    from mjpid.learning.a3c import apply_gradients
    from mjpid.learning.episodes import Stopped

    config = state.config
    cpus = ray.cluster_resources().get("CPU", 0)
    if cpus < config.workers:
        raise ConfigError(
            f"the Ray cluster has {cpus:g} CPU(s) and each of the {config.workers} workers "
            "needs one; add nodes or ask for fewer --workers"
        )
    remote = ray.remote(num_cpus=1, max_restarts=0)(WorkerActor)
    token = uuid.uuid4().hex[:8]
    n = config.workers
    actors: list = [None] * n
    generation = [0] * n
    holds = [0] * n  # the claimed episodes worker i flies
    heard = [0.0] * n  # when worker i last answered (time.monotonic)
    pending: dict = {}  # the call in flight of each running worker -> its index
    claimed = state.episodes
    restarts = 0

    def spawn(i: int) -> None:
        name = f"{ACTOR_PREFIX}{token}-w{i}-g{generation[i]}"
        actors[i] = remote.options(name=name).remote(
            i, config, state.design, state.episodes, flat_weights(state.nets)
        )
        pending[actors[i].start.remote()] = i
        heard[i] = time.monotonic()

    def replace(i: int, why: str) -> None:
        nonlocal restarts, claimed
        for ref in [r for r, j in pending.items() if j == i]:
            del pending[ref]
        ray.kill(actors[i])
        restarts += 1
        if restarts > max_restarts:
            raise TrainingError(
                f"A3C worker {i} was lost ({why}) and the run has used its {max_restarts} "
                "restart(s) (--max-restarts); the run stopped"
            )
        claimed -= holds[i]  # its round is flown again
        holds[i] = 0
        generation[i] += 1
        print(
            f"mjpid train: A3C worker {i} lost ({why}); restarted from the current global "
            f"weights (restart {restarts} of {max_restarts})",
            file=sys.stderr,
            flush=True,
        )
        spawn(i)

    try:
        for i in range(n):
            spawn(i)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
            if should_stop():
                raise Stopped
            if not ready:
                now = time.monotonic()
                for i in sorted({j for j in pending.values() if now - heard[j] > STALL_S}):
                    replace(i, f"no message for {STALL_S:.0f} s")
                continue
            i = pending.pop(ready[0])
            try:
                kind, payload = ray.get(ready[0])
            except RayActorError as exc:
                if exc.actor_init_failed:  # a bug or a bad config: a new actor fails alike
                    raise TrainingError(
                        f"A3C worker {i} failed to start:\n{exc.error_msg.rstrip()}"
                    ) from None
                replace(i, _why(exc))
                continue
            heard[i] = time.monotonic()
            if kind == "gradient":
                apply_gradients(state.nets, state.optimizer, unflatten(state.nets, payload))
                state.updates += 1
                pending[actors[i].reply.remote(flat_weights(state.nets))] = i
            elif kind == "claim":
                holds[i] = 0
                for summary in payload or ():
                    state.episodes += 1
                    log(i, summary)
                    if state.episodes - state.last_checkpoint >= config.checkpoint_every:
                        checkpoint()
                grant = max(0, min(config.envs, config.episodes - claimed))
                claimed += grant
                holds[i] = grant
                pending[actors[i].reply.remote(grant)] = i
            elif kind == "error":
                raise TrainingError(f"A3C worker {i} failed:\n{payload.rstrip()}")
            # "done": the worker's thread ended; nothing more to wait for
    finally:
        for actor in actors:
            if actor is not None:
                ray.kill(actor)


def _why(exc) -> str:
    """One line on why an actor died: the error's type and Ray's last line of detail."""
    lines = [x.strip() for x in str(exc).splitlines() if x.strip()]
    detail = lines[-1][:160] if lines else ""
    return f"{type(exc).__name__}: {detail}" if detail else type(exc).__name__


# ------------------------------------------------------------------------------------
# Sweeps
def _one_thread_call(fn: Callable, job):
    """fn(job) with torch on one thread (a task holds one CPU; as the `mp` sweeps), and
    Ctrl-C raising KeyboardInterrupt in it: Ray's soft cancel (`_cancel`) interrupts a task
    as Ctrl-C would, which does nothing where SIGINT is ignored, as it is in the workers of
    a local instance whose driver was started in the background (`nohup ... &`)."""
    torch.set_num_threads(1)
    with interrupts_raise():
        return fn(job)


def map_tasks(
    fn: Callable,
    jobs: list,
    *,
    cpus: list[int] | None = None,
    retries: int = 3,
    on_result: Callable[[int, object], None] | None = None,
) -> list:
    """fn(job) for every job as a Ray task (cpus[k] CPUs for job k, default 1; `retries`
    times again if its worker process dies), results in job order; on_result(k, result)
    as each arrives. Ray must be connected. A task that raises an mjpid error raises it
    here (one line); other errors carry the task's traceback. Leaving early (an error,
    Ctrl-C) interrupts the tasks still running as Ctrl-C would (`_cancel`)."""
    import ray
    from ray.exceptions import RayTaskError

    remote = ray.remote(_one_thread_call)
    cpus = [1] * len(jobs) if cpus is None else cpus
    have = ray.cluster_resources().get("CPU", 0)
    if cpus and max(cpus) > have:  # Ray would keep such a task waiting for ever
        raise ConfigError(
            f"a job needs {max(cpus)} CPUs and the Ray cluster has {have:g}; add nodes "
            "(or, locally, more cores)"
        )
    pending = {
        remote.options(num_cpus=c, max_retries=retries).remote(fn, job): k
        for k, (job, c) in enumerate(zip(jobs, cpus, strict=True))
    }
    results: list = [None] * len(jobs)
    try:
        with signals_between_waits() as deliver:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
                deliver()
                for ref in ready:
                    k = pending.pop(ref)
                    try:
                        results[k] = ray.get(ref)
                    except RayTaskError as exc:
                        if isinstance(exc.cause, MjpidError):
                            raise exc.cause from None
                        raise
                    if on_result is not None:
                        on_result(k, results[k])
    finally:
        _cancel(ray, list(pending))
    return results


def _cancel(ray, refs: list) -> None:
    """Stop these tasks as Ctrl-C stops a run: KeyboardInterrupt in each (its run saves a
    checkpoint on the way out), then, after `CANCEL_GRACE_S` or a second Ctrl-C, kill
    the worker processes of any still running."""
    if not refs:
        return
    try:
        for ref in refs:
            ray.cancel(ref, force=False)
        ray.wait(refs, num_returns=len(refs), timeout=CANCEL_GRACE_S)
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
