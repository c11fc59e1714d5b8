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
and then task after task, one at a time, so nothing is set up again per task.  Actors are restarted when their
process dies (a node lost, a worker killed) and their unfinished tasks retried there (up to
``TASK_RETRIES`` times: a task that kills every worker it meets is reported, not run for ever),
so a run loses no task; a task's result reaches the caller once, when it is done, and the callers write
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
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

__all__ = ["RAY_MISSING", "ClusterError", "add_ray_argument", "ray_problem", "session", "imap",
           "check_shared_folder", "worker_count"]

#: The one line a command prints when ``--ray`` is asked for and Ray is not installed.
RAY_MISSING = 'Ray is not installed: pip install -e ".[cluster]" (or pip install "ray[default]>=2.9")'

#: How often a task whose worker died is tried again (on the restarted worker) before it counts
#: as lost: a worker killed once costs nothing, a task that kills every worker it meets (a
#: crash in the physics, memory) does not run for ever.
TASK_RETRIES = 3
#: Seconds to wait for the workers to start (a cluster may be placing them on new nodes).
START_TIMEOUT = 600.0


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
def session(address: str, workers: int | None = None, cpus_per_worker: int = 1):
    """Ray started (``local``: with the CPUs of this machine, or ``workers`` x ``cpus_per_worker``
    where that is more, as a process pool may ask for more processes than cores) or joined (any
    other address) for the block; shut down after it if this call started or joined it (a
    caller already connected keeps its connection)."""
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
            cpus = max(os.cpu_count() or 1, (workers or 0) * cpus_per_worker)
            ray.init(address="local", num_cpus=cpus, **kwargs)
        else:
            ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ClusterError(f"--ray {address}: could not start or join Ray ({type(exc).__name__}: {exc})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def worker_count(ray, workers: int | None, cpus_per_worker: int = 1) -> int:
    """How many actors to start: ``workers``, else as many as the cluster's CPUs hold now (an
    autoscaling cluster's nodes still to come are not counted); never more than fit.

    Raises:
        ClusterError: no node has ``cpus_per_worker`` CPUs.
    """
    nodes = [n.get("Resources", {}).get("CPU", 0) for n in ray.nodes() if n.get("Alive")]
    if not nodes or max(nodes) < cpus_per_worker:
        raise ClusterError(f"no node of the Ray cluster has {cpus_per_worker} CPUs for one worker "
                           f"(nodes' CPUs: {sorted(int(c) for c in nodes)})")
    fit = int(sum(int(c) // cpus_per_worker for c in nodes))
    if workers and workers > fit:
        print(f"twin.cluster: {workers} workers of {cpus_per_worker} CPU(s) asked for, {fit} fit the cluster "
              f"now: running {fit}", file=sys.stderr)
    return min(workers, fit) if workers else fit


def _actor_class(ray):
    @ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=TASK_RETRIES)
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
        seen = ray.get([a.sees.remote(str(probe), token) for a in actors], timeout=START_TIMEOUT)
    except ray.exceptions.RayError as exc:
        raise ClusterError(f"the Ray workers could not check {folder}: {_first_line(exc)}") from None
    finally:
        probe.unlink(missing_ok=True)
    blind = sum(not s for s in seen)
    if blind:
        raise ClusterError(f"{blind} of {len(seen)} Ray workers do not see {folder}: the output folder must be "
                           "on a filesystem every node mounts at the same path (docs/cluster.md, 'Data')")


def imap(fn: Callable[[Any], Any], tasks: Iterable, workers: int = 1, initializer: Callable | None = None,
         initargs: tuple = (), ray: str | None = None, shared: Path | None = None,
         on_start: Callable[[dict], None] | None = None, cpus_per_worker: int = 1,
         lost: Callable[[Any, str], Any] | None = None) -> Iterator:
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
        lost: on Ray, ``lost(task, why)`` is yielded for a task whose worker died
            ``TASK_RETRIES + 1`` times running it (None: raise ``ClusterError``).

    Raises:
        ClusterError: one line: Ray could not start or join, the workers did not start, a task
            raised, or (without ``lost``) a task was lost.
    """
    if cpus_per_worker < 1:
        raise ValueError(f"cpus_per_worker must be >= 1, got {cpus_per_worker}")
    if ray is None:
        yield from _imap_processes(fn, tasks, workers, initializer, initargs, on_start)
        return
    problem = ray_problem(ray)
    if problem:
        raise ClusterError(problem)
    with session(ray, workers if ray == "local" else None, cpus_per_worker) as rt:
        yield from _imap_ray(rt, fn, list(tasks), workers, initializer, initargs, shared, on_start,
                             cpus_per_worker, lost)


def _imap_processes(fn, tasks, workers, initializer, initargs, on_start):
    workers = workers or 1
    if on_start:
        on_start({"workers": workers, "nodes": 1, "backend": "processes"})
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


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


def _start_workers(ray, n, initializer, initargs, cpus_per_worker) -> list:
    """``n`` workers, started and set up, or ``ClusterError`` naming why not."""
    Worker = _actor_class(ray)
    # The workers start in the caller's folder where they have it (this machine, or a shared
    # filesystem the caller works on), so that relative paths mean the same; the callers pass
    # their output folders absolute.
    cwd = os.getcwd()
    actors = [Worker.options(num_cpus=cpus_per_worker).remote(initializer, initargs, cwd) for _ in range(n)]
    try:
        ray.get([a.pid.remote() for a in actors], timeout=START_TIMEOUT)
    except ray.exceptions.GetTimeoutError:
        _kill(ray, actors)
        raise ClusterError(f"{n} Ray workers of {cpus_per_worker} CPU(s) did not start within {START_TIMEOUT:.0f} s "
                           f"(the cluster has {int(ray.cluster_resources().get('CPU', 0))} CPUs)") from None
    except ray.exceptions.RayError as exc:
        _kill(ray, actors)
        raise ClusterError(f"a Ray worker could not be set up: {_first_line(exc)}") from None
    return actors


def _kill(ray, actors) -> None:
    for a in actors:
        with contextlib.suppress(Exception):
            ray.kill(a)


def _imap_ray(ray, fn, tasks: list, workers, initializer, initargs, shared, on_start, cpus_per_worker, lost):
    if not tasks:
        return
    n = min(worker_count(ray, workers, cpus_per_worker), len(tasks))
    actors = _start_workers(ray, n, initializer, initargs, cpus_per_worker)
    try:
        if shared is not None:
            check_shared_folder(ray, actors, shared)
        if on_start:
            nodes = len({n_["NodeID"] for n_ in ray.nodes() if n_.get("Alive")})
            on_start({"workers": n, "nodes": nodes, "backend": "ray"})
        fn_ref = ray.put(fn)
        remaining = list(reversed(tasks))          # popped from the end: the tasks' own order
        pending: dict = {}                         # result ref -> (worker, task)

        def feed(actor) -> None:
            # One task at a time per worker: a worker that dies takes only the task it was
            # running with it (Ray counts a death against every task queued at a worker, so one
            # task that kills its worker each time would use up a queued task's retries too), and
            # the round trip a queue would hide is about 1 ms against tasks of seconds.
            if remaining:
                task = remaining.pop()
                pending[actor.run.remote(fn_ref, task)] = (actor, task)

        for a in actors:
            feed(a)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            actor, task = pending.pop(done[0])
            try:
                result = ray.get(done[0])
            except ray.exceptions.RayTaskError as exc:      # the task raised: a bug, not a fault
                raise ClusterError(f"a task failed on a Ray worker: {_first_line(getattr(exc, 'cause', None) or exc)}") from None
            except ray.exceptions.RayError as exc:          # its worker died TASK_RETRIES + 1 times
                why = f"lost after {TASK_RETRIES + 1} tries, its worker dying each time ({_first_line(exc)})"
                if lost is None:
                    raise ClusterError(f"a task was {why}") from None
                result = lost(task, why)
            feed(actor)
            yield result
    finally:
        _kill(ray, actors)
