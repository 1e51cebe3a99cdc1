"""Run independent tasks in this process, on a local process pool or on a ``dask.distributed``
cluster, yielding each result as it completes (the machinery of sweeps and scenario evaluations).

A task is ``(function, args)``; the function and its arguments must be picklable for the pool
and for dask (module-level functions, dataclasses, arrays). The function should not raise for a
failure of its own work (return a record saying so): an exception cancels the remaining tasks and
propagates.
"""

from __future__ import annotations

#: Seconds to wait for a dask scheduler.
SCHEDULER_TIMEOUT = 10


class ParallelError(ValueError):
    """The requested way of running is not usable (bad worker count, dask not installed)."""


class SchedulerConnectionError(RuntimeError):
    """The dask scheduler could not be reached."""


def check_workers(workers, scheduler) -> None:
    """``workers`` an integer >= 1, and not together with a scheduler; the scheduler a
    ``distributed.Client`` or an address ``[protocol://]host:port`` (:func:`scheduler_address`)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ParallelError(f"workers = {workers!r}: must be an integer >= 1")
    if scheduler is not None and workers > 1:
        raise ParallelError("workers and scheduler exclude each other: the scheduler's cluster sets the workers")
    if scheduler is not None and not hasattr(scheduler, "submit"):
        scheduler_address(scheduler)


def scheduler_address(scheduler) -> tuple:
    """(protocol, host, port) of a scheduler address ``[tcp://|tls://]host:port`` (host and port None
    for dask's other protocols, ``inproc://...``, which dask itself parses); ParallelError, naming the
    address, for anything else."""
    text = scheduler if isinstance(scheduler, str) else None
    protocol, _, rest = (text or "").rpartition("://")
    if text is not None and protocol.isalpha() and protocol not in ("tcp", "tls") and rest:
        return protocol, None, None
    host, _, port = rest.rpartition(":")
    if text is None or protocol not in ("", "tcp", "tls") or not host or not port.isdigit() \
            or not 0 < int(port) < 65536:
        raise ParallelError(f"scheduler = {scheduler!r}: expected an address [tcp://]HOST:PORT "
                            "(e.g. tcp://127.0.0.1:8786) or a distributed.Client")
    return protocol or "tcp", host.strip("[]"), int(port)


def _reachable(scheduler):
    """SchedulerConnectionError unless the scheduler's port accepts a connection: checked before a
    Client is made, since a Client that fails to connect leaves a broken object behind."""
    import socket

    _, host, port = scheduler_address(scheduler)
    if host is None:
        return
    try:
        socket.create_connection((host, port), timeout=SCHEDULER_TIMEOUT).close()
    except OSError as exc:
        raise SchedulerConnectionError(f"cannot reach the dask scheduler {scheduler!r} within {SCHEDULER_TIMEOUT} s "
                                       f"({exc.strerror or type(exc).__name__})") from None


def run_tasks(function, arguments: list, workers: int = 1, scheduler=None):
    """(stream of ``function(*args)`` results in completion order, a description of where they run)."""
    check_workers(workers, scheduler)
    arguments = list(arguments)
    if scheduler is not None:
        return _dask(function, arguments, scheduler), f"dask scheduler {scheduler}"
    if workers > 1 and len(arguments) > 1:
        return _process_pool(function, arguments, workers), f"{workers} local processes"
    return (function(*args) for args in arguments), "in-process"


def _process_pool(function, arguments, workers):
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: a forked CasADi/BLAS state is not safe to reuse, and spawn behaves the same
    # on every platform
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(function, *args) for args in arguments]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise


def _dask(function, arguments, scheduler):
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - depends on the installation
        raise ParallelError("scheduler: needs dask.distributed: pip install 'hoist_ocp[distributed]'") from None
    own = not isinstance(scheduler, Client)
    if own:
        _reachable(scheduler)
    try:
        client = Client(scheduler, set_as_default=False, timeout=SCHEDULER_TIMEOUT) if own else scheduler
    except (OSError, TimeoutError) as exc:
        raise SchedulerConnectionError(f"cannot reach the dask scheduler {scheduler!r} within {SCHEDULER_TIMEOUT} s "
                                       f"({type(exc).__name__})") from None
    try:
        # pure=False: every task is computed once even where two hash alike
        futures = [client.submit(function, *args, pure=False) for args in arguments]
        try:
            for fut in as_completed(futures, loop=client.loop):
                yield fut.result()
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        if own:
            client.close()
