"""Ranks for `train` and `evaluate`: torch.distributed (gloo, CPU tensors) under torchrun or
``--workers N`` on one machine; one code path for both, and for a single process.

    code = run(fn, workers, *payload)     # fn(world, *payload) -> exit status, on every rank

- launched by torchrun (RANK, WORLD_SIZE, MASTER_ADDR, MASTER_PORT set): this process is one
  rank of the group torchrun describes (``init_method='env://'``);
- ``workers`` > 1: ``workers`` ranks on this machine started by torch.multiprocessing spawn,
  rendezvous ``tcp://127.0.0.1:PORT`` (a free port); the exit status is the first failing
  rank's (Ctrl-C reaches the ranks, which stop as their command does);
- else: ``fn(World())`` in this process, no process group (today's single-process path).

Every rank of a group runs with one torch thread (a caller may raise it: ``train
--threads``). ``World`` is what the work sees: its rank, the group's size, which of n items
are its own (``mine``: round robin; ``deal``: by their costs), and the few collectives the
commands use. Work split either way and put back together in the items' order gives the
single-process result: rows are exchanged, never summed in an order that depends on the
world size or on which rank computed them.
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import os
import signal
import socket
import sys
import threading
from collections.abc import Callable

import torch

#: A collective waits this long for its slowest rank (a rank that fails ends the group
#: sooner: torchrun and spawn stop the others).
TIMEOUT = datetime.timedelta(hours=24)
BACKEND = 'gloo'
TORCHRUN_ENV = ('RANK', 'WORLD_SIZE', 'MASTER_ADDR', 'MASTER_PORT')


@dataclasses.dataclass(frozen=True)
class World:
    """This process's place in the group: ``rank`` of ``size`` (size 1: no group)."""

    rank: int = 0
    size: int = 1

    def __post_init__(self):
        if not 0 <= self.rank < self.size:
            raise ValueError(f'rank {self.rank} outside a world of {self.size}')

    @property
    def lead(self) -> bool:
        """Rank 0: the one that prints, draws the progress bar and writes the outputs."""
        return self.rank == 0

    def mine(self, n: int) -> list[int]:
        """The indices of ``range(n)`` this rank works on (round robin)."""
        return list(range(self.rank, n, self.size))

    def deal(self, costs) -> list[int]:
        """The indices of ``costs`` this rank works on, dealt by cost: longest first, each to
        the rank with the least dealt so far (ties: the lower index, the lower rank), so
        equal costs deal as ``mine`` does. Every rank must pass the same costs."""
        load = [0.0] * self.size
        out = []
        for j in sorted(range(len(costs)), key=lambda j: (-float(costs[j]), j)):
            r = min(range(self.size), key=lambda r: (load[r], r))
            load[r] += float(costs[j])
            if r == self.rank:
                out.append(j)
        return sorted(out)

    def gather(self, obj) -> list | None:
        """Every rank's ``obj`` in rank order on rank 0 (None on the others)."""
        if self.size == 1:
            return [obj]
        out = [None] * self.size if self.lead else None
        torch.distributed.gather_object(obj, out, dst=0)
        return out

    def share_rows(self, rows: dict[int, torch.Tensor], n: int, width: int) -> torch.Tensor:
        """The (n, width) float64 table whose row j is ``rows[j]`` of the rank that holds it
        (each row on exactly one rank): an all_reduce sum of zero-padded tables, exact since
        every entry is one rank's value plus zeros."""
        table = torch.zeros(n, width, dtype=torch.float64)
        for j, row in rows.items():
            table[j] = row
        if self.size > 1:
            torch.distributed.all_reduce(table)
        return table

    def errors(self, message: str | None) -> list[str]:
        """Every rank's ``message`` (None: no error), distinct, in rank order, on every rank:
        ranks that meet the same bad input report it once, and all stop together."""
        got = [message]
        if self.size > 1:
            got = [None] * self.size
            torch.distributed.all_gather_object(got, message)
        return list(dict.fromkeys(m for m in got if m is not None))

    def any(self, flag: bool) -> bool:
        """True on every rank when ``flag`` is true on one."""
        if self.size == 1:
            return bool(flag)
        t = torch.tensor([int(bool(flag))])
        torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
        return bool(t.item())

    def barrier(self) -> None:
        if self.size > 1:
            torch.distributed.barrier()


def launched_by_torchrun() -> bool:
    return all(k in os.environ for k in TORCHRUN_ENV)


def writes_outputs() -> bool:
    """Whether this process writes the run's outputs (and so takes their lock): a process
    on its own or starting ``--workers``, and under torchrun rank 0 only."""
    return not launched_by_torchrun() or os.environ['RANK'] == '0'


def check_workers(workers: int) -> None:
    """ValueError (one line) for a ``--workers`` that cannot be honoured."""
    if workers < 1:
        raise ValueError(f'--workers must be at least 1, got {workers}')
    if workers > 1 and launched_by_torchrun():
        raise ValueError('--workers N and torchrun both start ranks: use one of them')


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def run(fn: Callable[..., int], workers: int, *payload, interrupted: str = '') -> int:
    """``fn(world, *payload)`` on every rank (module docstring); the exit status. A Ctrl-C
    that reaches ``fn`` on a rank ends it with 130, rank 0 printing ``interrupted``."""
    check_workers(workers)
    fn = functools.partial(_guarded, fn, interrupted)      # picklable for spawn
    if launched_by_torchrun():
        return _in_group(fn, int(os.environ['RANK']), int(os.environ['WORLD_SIZE']),
                         'env://', payload)
    if workers > 1:
        return _spawn(fn, workers, payload)
    return fn(World(), *payload)


def _guarded(fn, interrupted: str, world: World, *payload) -> int:
    try:
        return fn(world, *payload)
    except KeyboardInterrupt:
        if world.lead and interrupted:
            print(interrupted, file=sys.stderr)
        return 130


def _in_group(fn, rank: int, size: int, init_method: str, payload) -> int:
    torch.set_num_threads(1)
    torch.distributed.init_process_group(BACKEND, init_method=init_method, rank=rank,
                                         world_size=size, timeout=TIMEOUT)
    try:
        return fn(World(rank, size), *payload)
    finally:
        torch.distributed.destroy_process_group()


def _spawned(rank: int, fn, size: int, port: int, payload) -> None:
    """One rank started by ``_spawn``, in a process group of its own (a terminal's Ctrl-C
    reaches the parent only, which passes each signal on once); a non-zero status leaves as
    the process's exit code (spawn then stops the other ranks and reports it)."""
    os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        code = _in_group(fn, rank, size, f'tcp://127.0.0.1:{port}', payload)
    except KeyboardInterrupt:
        code = 130
    sys.stdout.flush()
    if code:
        sys.exit(code)


def _spawn(fn, workers: int, payload) -> int:
    """``workers`` ranks of ``fn`` (``_spawned``); SIGINT and SIGTERM to this process are
    passed on to every rank; returns the first failing rank's exit status, else 0."""
    import logging

    import torch.multiprocessing as mp

    ctx = mp.spawn(_spawned, args=(fn, workers, free_port(), payload), nprocs=workers,
                   join=False)

    def forward(signum, frame):
        for p in ctx.processes:
            if p.is_alive():
                os.kill(p.pid, signum)

    main = threading.current_thread() is threading.main_thread()
    old = {s: signal.signal(s, forward) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
    quiet = logging.getLogger('torch.multiprocessing.spawn')
    level = quiet.level
    quiet.setLevel(logging.ERROR)      # ranks report their own errors; no "Terminating …"
    try:
        while not ctx.join():
            pass
    except mp.ProcessExitedException as exc:
        code = exc.exit_code
        return code if code > 0 else 128 - code       # killed by signal s: 128 + s
    finally:
        quiet.setLevel(level)
        for s, h in old.items():
            signal.signal(s, h)
    return 0
