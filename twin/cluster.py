"""Parallel work on this machine's processes or on a Ray cluster, with one interface.

The commands that produce data or run trials (``twin.datagen``, ``twin.datagen.densify``,
``twin.evaluate --sgt``, ``twin.mounts``, ``experiments.run``) hand their work here as a list of
tasks and a module-level function; :func:`imap` runs them and yields each task's (compact)
result in completion order, while the caller writes its manifest or report as results arrive:

* ``ray=None``: in this process (``workers <= 1``) or a pool of ``workers`` processes;
* ``ray="local"``: a Ray instance started on this machine for the run (``workers`` CPUs, default
  all of them);
* ``ray="auto"``, ``"HOST:PORT"`` or ``"ray://HOST:PORT"``: a running cluster joined
  (``ray start --head`` on a lab machine, ``ray up`` on a cloud; docs/cluster.md).

On Ray, the work runs in one actor per worker CPU (``workers``, default the cluster's CPUs): the
actor runs the task's ``initializer`` once (the object pool, the model, the robot description)
and then task after task, so nothing is set up again per task.  Actors are restarted when their
process dies (a node lost, a worker killed) and their unfinished tasks retried there, so a run
loses no task; a task's result reaches the caller once, when it is done, and the callers write
each task's files by its own seed and under temporary names, so a retried task writes the same
files again and its manifest line once.  Results are records (a few hundred bytes); images and
trial folders are written by the workers to the output folder, which on a cluster must be a
filesystem every node mounts at the same path (:func:`check_shared_folder` refuses to start
otherwise).

Ray is an optional extra (``pip install -e ".[cluster]"``); without it, ``--ray`` exits 2 with
one line saying so (:func:`ray_problem`).
"""
from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

__all__ = ["RAY_MISSING", "ClusterError", "add_ray_argument", "ray_problem", "session", "imap",
           "check_shared_folder", "worker_count"]

#: The one line a command prints when ``--ray`` is asked for and Ray is not installed.
RAY_MISSING = 'Ray is not installed: pip install -e ".[cluster]" (or pip install "ray[default]>=2.9")'

#: Tasks kept queued at each actor beyond the one it runs: its next task is there when it
#: finishes one, so the round trip to the caller is hidden.
QUEUED_PER_WORKER = 1


class ClusterError(RuntimeError):
    """The cluster cannot run the work (not reachable, no shared output folder, a task failed)."""


def add_ray_argument(parser, what: str = "the work") -> None:
    """The ``--ray ADDRESS`` option of a command."""
    parser.add_argument(
        "--ray", metavar="ADDRESS", default=None,
        help=f"run {what} as Ray tasks: 'local' starts Ray on this machine, 'auto' or ray://HOST:PORT "
             "(or HOST:PORT) joins a running cluster, whose nodes must see the output folder at the same "
             "path (docs/cluster.md; needs pip install -e \".[cluster]\")")


def ray_problem(address: str | None) -> str | None:
    """Why ``--ray address`` cannot be used here, as one line, or None (also None without --ray)."""
    if address is None:
        return None
    if not address or address.strip() != address:
        return f"--ray needs an address: local, auto, HOST:PORT or ray://HOST:PORT, got {address!r}"
    try:
        import ray  # noqa: F401
    except ImportError:
        return RAY_MISSING
    if address not in ("local", "auto") and ":" not in address:
        return f"--ray {address}: expected local, auto, HOST:PORT or ray://HOST:PORT"
    return None


@contextlib.contextmanager
def session(address: str, workers: int | None = None):
    """Ray started (``local``) or joined (any other address) for the block; shut down after it
    if this call started or joined it (a caller already connected keeps its connection)."""
    import ray

    if ray.is_initialized():
        yield ray
        return
    kwargs = dict(log_to_driver=True, include_dashboard=False, configure_logging=True,
                  logging_level="warning")
    try:
        if address == "local":
            # Ray's workers import the project from the caller's environment: the repository
            # (an editable install) or site-packages.  Ray runs its workers at nice 15 (its
            # worker_niceness), below everything else on the machine: beside any other job they
            # get a fraction of a core (a scene took 9x its time here beside a training run).  A
            # local run's workers get the caller's own priority, as a process pool's do (so
            # ``nice -n 5 python -m twin.datagen --ray local`` lowers them all); a cluster's
            # nodes keep what ``ray start`` gave them.
            os.environ.setdefault("RAY_worker_niceness", str(os.nice(0)))
            # address="local": a new instance of its own, even where another runs on this machine.
            ray.init(address="local", num_cpus=workers or os.cpu_count(), **kwargs)
        else:
            ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ClusterError(f"--ray {address}: could not start or join Ray ({type(exc).__name__}: {exc})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def worker_count(ray, workers: int | None, cpus_per_worker: int = 1) -> int:
    """How many actors to start: ``workers``, else as many as the cluster's CPUs hold."""
    if workers:
        return workers
    return max(1, int(ray.cluster_resources().get("CPU", 1)) // cpus_per_worker)


def ray_local(ray) -> bool:
    """Whether every node of the Ray session is this machine."""
    import socket

    here = {socket.gethostname(), "127.0.0.1"}
    try:
        here.add(socket.gethostbyname(socket.gethostname()))
    except OSError:
        pass
    return all(n.get("NodeManagerAddress") in here or n.get("NodeManagerHostname") in here
               for n in ray.nodes() if n.get("Alive"))


def _actor_class(ray):
    @ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=-1)
    class Worker:
        """One worker process: set up once, then runs task after task."""

        def __init__(self, initializer, initargs, cwd):
            if cwd and os.path.isdir(cwd):
                os.chdir(cwd)       # relative paths in the tasks mean what they mean to the caller
            if initializer is not None:
                initializer(*initargs)
            self.started = time.time()

        def run(self, fn, task):
            return fn(task)

        def pid(self) -> int:
            return os.getpid()

        def sees(self, path: str, token: str) -> bool:
            try:
                return Path(path).read_text() == token
            except OSError:
                return False

    return Worker


def check_shared_folder(ray, actors: Sequence, folder: Path) -> None:
    """Raise ``ClusterError`` unless every actor sees ``folder`` as this process does (a
    token file written here is read back by each)."""
    folder = Path(folder).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex
    probe = folder / f".cluster-probe-{token}"
    probe.write_text(token)
    try:
        seen = ray.get([a.sees.remote(str(probe), token) for a in actors])
    finally:
        probe.unlink(missing_ok=True)
    blind = sum(not s for s in seen)
    if blind:
        raise ClusterError(f"{blind} of {len(seen)} Ray workers do not see {folder}: the output folder must be "
                           "on a filesystem every node mounts at the same path (docs/cluster.md, 'Data')")


def imap(fn: Callable[[Any], Any], tasks: Iterable, workers: int = 1, initializer: Callable | None = None,
         initargs: tuple = (), ray: str | None = None, shared: Path | None = None,
         on_start: Callable[[dict], None] | None = None, cpus_per_worker: int = 1) -> Iterator:
    """``fn(task)`` for every task, results in completion order.

    Args:
        fn, initializer: module-level functions (they travel by name to the workers);
            ``initializer(*initargs)`` runs once in each worker before its first task.
        workers: processes (``ray=None``: 1 runs here, more a process pool); on Ray the actors,
            None or 0 for one per CPU of the cluster.
        ray: None for this machine's processes, else a ``--ray`` address.
        shared: a folder the workers write into: on Ray, checked to be visible to every worker.
        on_start: called once the workers are up with ``{"workers", "nodes", "backend"}``.
        cpus_per_worker: on Ray, the CPUs each worker holds (its torch and OpenMP threads: Ray
            sets ``OMP_NUM_THREADS`` to it); a training run wants several, a scene one.
    """
    if cpus_per_worker < 1:
        raise ValueError(f"cpus_per_worker must be >= 1, got {cpus_per_worker}")
    if ray is None:
        yield from _imap_processes(fn, tasks, workers, initializer, initargs, on_start)
        return
    problem = ray_problem(ray)
    if problem:
        raise ClusterError(problem)
    with session(ray, workers if ray == "local" else None) as rt:
        yield from _imap_ray(rt, fn, list(tasks), workers, initializer, initargs, shared, on_start,
                             cpus_per_worker)


def _imap_processes(fn, tasks, workers, initializer, initargs, on_start):
    if on_start:
        on_start({"workers": max(1, workers), "nodes": 1, "backend": "processes"})
    if workers <= 1:
        if initializer is not None:
            initializer(*initargs)
        yield from map(fn, tasks)
        return
    ctx = mp.get_context("spawn" if os.name == "nt" else "fork")
    pool = ctx.Pool(workers, initializer=initializer, initargs=initargs, maxtasksperchild=200)
    try:
        yield from pool.imap_unordered(fn, tasks)
    finally:
        pool.terminate()
        pool.join()


def _imap_ray(ray, fn, tasks: list, workers, initializer, initargs, shared, on_start, cpus_per_worker):
    if not tasks:
        return
    n = min(worker_count(ray, workers, cpus_per_worker), len(tasks))
    Worker = _actor_class(ray)
    # On this machine the workers start in the caller's folder; on a cluster the callers pass
    # absolute paths (a node's working folder is its own).
    cwd = os.getcwd() if ray_local(ray) else None
    actors = [Worker.options(num_cpus=cpus_per_worker).remote(initializer, initargs, cwd) for _ in range(n)]
    try:
        if shared is not None:
            check_shared_folder(ray, actors, shared)
        if on_start:
            nodes = len({n_["NodeID"] for n_ in ray.nodes() if n_.get("Alive")})
            on_start({"workers": n, "nodes": nodes, "backend": "ray"})
        fn_ref = ray.put(fn)
        remaining = list(reversed(tasks))          # popped from the end: the tasks' own order
        pending: dict = {}
        busy = {id(a): 0 for a in actors}

        def feed(actor) -> None:
            # One task running and, while the work lasts, one queued behind it; near the end a
            # task goes to whichever worker is free, so no worker sits on a queued task while
            # another is idle.
            while remaining and (busy[id(actor)] == 0 or
                                 (busy[id(actor)] <= QUEUED_PER_WORKER and len(remaining) > len(actors))):
                pending[actor.run.remote(fn_ref, remaining.pop())] = actor
                busy[id(actor)] += 1

        for a in actors:
            feed(a)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            actor = pending.pop(done[0])
            busy[id(actor)] -= 1
            try:
                result = ray.get(done[0])
            except ray.exceptions.RayTaskError as exc:
                raise ClusterError(f"a task failed on a Ray worker: {exc}") from None
            feed(actor)
            for a in actors:            # a worker left idle near the end takes what is left
                if busy[id(a)] == 0:
                    feed(a)
            yield result
    finally:
        for a in actors:
            with contextlib.suppress(Exception):
                ray.kill(a)


def actor_pids(ray_address: str | None = None) -> list[int]:
    """The process ids of this session's live twin workers (Ray's state API; for the fault
    tests and for operators who want to see them)."""
    from ray.util.state import list_actors

    return [a.pid for a in list_actors(filters=[("class_name", "=", "Worker"), ("state", "=", "ALIVE")])
            if getattr(a, "pid", None)]
