"""Where flights run: in this process, a local process pool, or a Dask cluster.

Every engine calls ``lockstep.campaigns.flight.fly_seed(campaign, seed)`` and yields the
rows as flights end (in any order: the store sorts by seed). At most a few flights per
worker are queued at a time, so a million-flight campaign holds little in memory and a
kill loses only what was queued or in progress.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from lockstep.campaigns.flight import error_row, fly_seed
from lockstep.campaigns.spec import Campaign

ENGINES = ("process", "dask")


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_flights(campaign: Campaign, seeds: Iterable[int], *, engine: str = "process",
                workers: int | None = None, scheduler: str | None = None,
                ) -> Iterator[dict[str, Any]]:
    seeds = list(seeds)
    if not seeds:
        return iter(())
    if engine == "dask":
        return _dask(campaign, seeds, workers, scheduler)
    if engine != "process":
        raise ValueError(f"unknown engine {engine!r}; have {ENGINES}")
    if scheduler is not None:
        raise ValueError("--scheduler is for --engine dask")
    workers = workers or default_workers()
    if workers == 1:
        return (fly_seed(campaign, s) for s in seeds)
    return _pool(campaign, seeds, workers)


def _watch_parent(parent_pid: int) -> None:
    """Pool worker initialiser: exit when the campaign process is gone (even by SIGKILL).

    A pool worker blocks on its task queue, which it holds both ends of, so it would
    never see the parent die and would stay an orphan, flying on for nobody.
    """
    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _pool(campaign: Campaign, seeds: list[int], workers: int) -> Iterator[dict[str, Any]]:
    # spawn, not fork: a clean interpreter per worker (no copied threads or locks), and
    # the same start as a Dask worker's.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context,
                             initializer=_watch_parent, initargs=(os.getpid(),)) as pool:
        pending: dict[Future, int] = {}
        queue = iter(seeds)
        for seed in queue:
            pending[pool.submit(fly_seed, campaign, seed)] = seed
            if len(pending) >= 2 * workers:
                break
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                seed = pending.pop(future)
                try:
                    yield future.result()
                except BrokenProcessPool as e:
                    # A worker died (killed, out of memory): this pool is gone. The rows
                    # flown so far are kept; a rerun flies the rest.
                    yield error_row(campaign, seed, f"worker died: {e}")
                    raise RuntimeError("a pool worker died; rerun the same command to fly "
                                       "the remaining flights") from e
                following = next(queue, None)
                if following is not None:
                    pending[pool.submit(fly_seed, campaign, following)] = following


def code_fingerprint() -> dict[str, str]:
    """What a flight's row depends on besides its inputs: this code and numpy's version.

    Rows are only comparable between workers that agree on it (a cluster's workers may
    have been installed from another checkout).
    """
    import hashlib
    import importlib

    import numpy

    digest = hashlib.sha256()
    for name in ("sitl", "companion", "missions", "lockstep"):
        root = Path(importlib.import_module(name).__file__).parent
        for path in sorted(root.rglob("*")):
            if path.suffix in (".py", ".toml", ".plan") and "__pycache__" not in path.parts:
                digest.update(str(path.relative_to(root.parent)).encode())
                digest.update(path.read_bytes())
    return {"code_sha256": digest.hexdigest(), "numpy": numpy.__version__,
            "python": sys.version.split()[0]}


def _dask(campaign: Campaign, seeds: list[int], workers: int | None,
          scheduler: str | None) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as e:
        raise RuntimeError("--engine dask needs Dask: pip install 'powerline-inspect[dask]' "
                           "(or 'dask[distributed]')") from e
    cluster = None
    if scheduler is None:
        # Everything on loopback, no dashboard: nothing listens beyond this machine.
        cluster = LocalCluster(n_workers=workers or default_workers(), threads_per_worker=1,
                               processes=True, host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        mine = code_fingerprint()
        theirs = client.run(code_fingerprint)
        differ = {w: f for w, f in theirs.items() if f != mine}
        if differ:
            raise RuntimeError(f"Dask workers run other code than this campaign process "
                               f"(rows would not be comparable): {differ} vs {mine}")
        nworkers = max(1, len(client.scheduler_info().get("workers", {})), workers or 0)
        shared = client.scatter(campaign, broadcast=True)
        queue = iter(seeds)
        futures = as_completed()
        seed_of: dict[str, int] = {}

        def submit(seed: int) -> None:
            future = client.submit(fly_seed, shared, seed, pure=False)
            seed_of[future.key] = seed
            futures.add(future)

        for seed in queue:
            submit(seed)
            if futures.count() >= 2 * nworkers:
                break
        for future in futures:
            try:
                row = future.result()
            except Exception as e:  # the worker was lost (Dask retried, then gave up)
                row = error_row(campaign, seed_of[future.key],
                                f"{type(e).__name__}: {e}")
            seed_of.pop(future.key, None)
            future.release()
            yield row
            seed = next(queue, None)
            if seed is not None:
                submit(seed)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
